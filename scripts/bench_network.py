#!/usr/bin/env python3
"""Benchmark fm-network's Consistent ZoomOut against pyFM 1.3.1's FMN.zoomout_refine on the same
inputs (issue 21).

N FAUST_r shapes (tr_reg_000 .. N-1), spectra k = 40 from fm-eigs, every ordered pair an edge
with a K = 10 map fitted to the .vts ground truth (30 % of the edges to the .sym.vts flip, as in
tests/python/test_network_pyfm.py). Both run Consistent ZoomOut 10 -> 30 by 5, adjacency
weights, isometric, no subsample. fm-network: one process, wall clock (reading the spectra and
maps, writing the edges' maps). pyFM: a child process, timed from np.load of the same files to
the end of zoomout_refine (imports not counted), BLAS pinned to one thread and unpinned; the
faster is quoted. Prints a JSON line; --out writes it.
"""
import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release"
FR = ROOT.parent / "shared" / "data" / "faust_r_5k"

PYFM = r"""
import sys, time, types, json, numpy as np, scipy.sparse as sp, warnings
warnings.filterwarnings("ignore")
from pyFM.FMN import FMN
d, n, k, kf, step = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
t = time.perf_counter()
ms = []
for i in range(n):
    z = np.load(f"{d}/s{i}.npz")
    ms.append(types.SimpleNamespace(eigenvalues=z["evals"], eigenvectors=z["evecs"], A=sp.diags(z["mass"]).tocsc(), n_vertices=len(z["mass"])))
maps = {(i, j): np.load(f"{d}/C_{i}_{j}.npy") for i in range(n) for j in range(n) if i != j}
f = FMN(ms, maps_dict=maps)
f.zoomout_refine(nit=(kf - k) // step, step=step, subsample=0, isometric=True, weight_type="adjacency", cclb_ratio=0.9)
print(json.dumps({"seconds": time.perf_counter() - t}))
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--shapes", type=int, default=10)
    ap.add_argument("--out")
    a = ap.parse_args()
    n, k, kf, step = a.shapes, 10, 30, 5
    d = pathlib.Path(tempfile.mkdtemp(prefix="bench_network_"))
    names = [f"tr_reg_{i:03d}" for i in range(n)]
    vts = lambda nm, sym=False: np.loadtxt(FR / "corres" / f"{nm}{'.sym' if sym else ''}.vts", dtype=np.int64) - 1
    for i, nm in enumerate(names):
        subprocess.run([BIN / "fm-eigs", FR / f"{nm}.off", "-k", "40", "-o", d / f"s{i}.npz", "-q"], check=True)
    z = [np.load(d / f"s{i}.npz") for i in range(n)]
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
    rng = np.random.default_rng(0)
    flipped = set(map(tuple, np.array(pairs)[rng.choice(len(pairs), int(0.3 * len(pairs)), replace=False)]))
    lines = []
    for i, j in pairs:
        va, vb = vts(names[i]), vts(names[j], sym=(i, j) in flipped)
        np.save(d / f"C_{i}_{j}.npy", np.linalg.lstsq(z[j]["evecs"][vb, :k], z[i]["evecs"][va, :k], rcond=None)[0])
        lines.append(f"{i} {j} C_{i}_{j}.npy\n")
    (d / "edges.txt").write_text("".join(lines))
    (d / "shapes.txt").write_text("".join(f"s{i}.npz\n" for i in range(n)))
    t = time.perf_counter()
    subprocess.run([BIN / "fm-network", "--shapes", d / "shapes.txt", "--edges", d / "edges.txt", "-k", str(k), "--zoomout-iters", str((kf - k) // step),
                    "--step", str(step), "--pairs", "edges", "-o", d / "out", "-q"], check=True)
    ours = time.perf_counter() - t
    res = {}
    for label, env in [("pinned", {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}), ("unpinned", {})]:
        r = subprocess.run([sys.executable, "-c", PYFM, str(d), str(n), str(k), str(kf), str(step)], check=True, capture_output=True, text=True, env={**os.environ, **env})
        res[label] = json.loads(r.stdout.strip().splitlines()[-1])["seconds"]
    best = min(res.values())
    out = {"shapes": n, "edges": len(pairs), "k": k, "k_final": kf, "step": step, "fm_network_s": round(ours, 3),
           "pyfm_pinned_s": round(res["pinned"], 3), "pyfm_unpinned_s": round(res["unpinned"], 3), "ratio": round(best / ours, 2)}
    print(json.dumps(out))
    if a.out:
        pathlib.Path(a.out).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
