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

--camel: pyFM's own example instead (examples/functional_map_network/FMN_base.ipynb):
camel_gallop, 10 frames, 30 noisy point maps, spectra k = 80 from fm-eigs fed to both, K = 30,
compute_CCLB(m = 20) then zoomout_refine(nit = 10, step = 5, subsample = 3000, isometric,
weight_type = "icsm", cclb_ratio = 0.9) with fm-network's farthest point samples; the final
point maps' agreement is printed and must be >= 95 % on every edge.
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
CAMEL = ROOT.parent / "shared" / "data" / "pyfm-examples" / "camel_gallop"

PYFM_CAMEL = r"""
import sys, time, types, json, numpy as np, scipy.sparse as sp, warnings
warnings.filterwarnings("ignore")
from pyFM.FMN import FMN
import pyFM.spectral as spectral
d = sys.argv[1]
t = time.perf_counter()
ms = []
for i in range(10):
    z = np.load(f"{d}/s{i}.npz")
    ms.append(types.SimpleNamespace(eigenvalues=z["evals"], eigenvectors=z["evecs"], A=sp.diags(z["mass"]).tocsc(), n_vertices=len(z["mass"])))
edges = [tuple(map(int, l.split()[:2])) + (l.split()[2],) for l in open(f"{d}/edges.txt")]
maps = {(i, j): spectral.mesh_p2p_to_FM(np.loadtxt(p, dtype=int), ms[i], ms[j], dims=30) for i, j, p in edges}
f = FMN(ms, maps_dict=maps)
kept, orig = [], f.compute_p2p
f.compute_p2p = lambda *a, **kw: (orig(*a, **kw), kept.append(dict(f.p2p)))[0]
f.compute_CCLB(20, verbose=False)
f.zoomout_refine(nit=10, step=5, subsample=np.load(f"{d}/out/subsample.npy"), isometric=True, weight_type="icsm", cclb_ratio=0.9)
sec = time.perf_counter() - t
for (i, j), p in kept[-1].items():
    np.save(f"{d}/pyfm_p2p_{i}_{j}.npy", p)
print(json.dumps({"seconds": sec}))
"""
PIN = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def camel(a):
    import re
    d = pathlib.Path(tempfile.mkdtemp(prefix="bench_network_camel_"))
    for i in range(10):
        subprocess.run([BIN / "fm-eigs", CAMEL / f"camel-gallop-{i + 1:02d}.off", "-k", "80", "-o", d / f"s{i}.npz", "-q"], check=True)
    lines = []
    for f in sorted((CAMEL / "maps").iterdir()):
        x, y = map(int, re.fullmatch(r"(\d+)_to_(\d+)", f.name).groups())
        lines.append(f"{y - 1} {x - 1} {f}\n")  # a_to_b: p2p_ij with i = b - 1, j = a - 1
    (d / "edges.txt").write_text("".join(lines))
    (d / "shapes.txt").write_text("".join(f"s{i}.npz\n" for i in range(10)))
    t = time.perf_counter()
    subprocess.run([BIN / "fm-network", "--shapes", d / "shapes.txt", "--edges", d / "edges.txt", "-k", "30", "--weights", "icsm", "--zoomout-iters", "10",
                    "--step", "5", "--subsample", "3000", "--pairs", "edges", "-o", d / "out", "-q"], check=True)
    ours = time.perf_counter() - t
    res = {}
    for label in a.pyfm_modes.split(","):
        env = PIN if label == "pinned" else {}
        r = subprocess.run([sys.executable, "-c", PYFM_CAMEL, str(d)], check=True, capture_output=True, text=True, env={**os.environ, **env})
        res[label] = json.loads(r.stdout.strip().splitlines()[-1])["seconds"]
    agree = []
    for l in lines:
        i, j = map(int, l.split()[:2])
        agree.append(float(np.mean(np.load(d / "out" / f"p2p_{i}_{j}.npy") == np.load(d / f"pyfm_p2p_{i}_{j}.npy"))))
    best = min(res.values())
    out = {"dataset": "camel_gallop (pyFM FMN_base notebook)", "shapes": 10, "edges": len(lines), "k": 30, "k_final": 80, "step": 5, "subsample": 3000,
           "weights": "icsm", "fm_network_s": round(ours, 3), **{f"pyfm_{k}_s": round(v, 3) for k, v in res.items()}, "ratio": round(best / ours, 2),
           "p2p_agreement_min": min(agree), "p2p_agreement_mean": float(np.mean(agree))}
    print(json.dumps(out))
    if a.out:
        pathlib.Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    assert min(agree) >= 0.95, agree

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
    ap.add_argument("--camel", action="store_true")
    ap.add_argument("--pyfm-modes", default="pinned,unpinned")
    a = ap.parse_args()
    if a.camel:
        return camel(a)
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
    for label in a.pyfm_modes.split(","):
        env = PIN if label == "pinned" else {}
        r = subprocess.run([sys.executable, "-c", PYFM, str(d), str(n), str(k), str(kf), str(step)], check=True, capture_output=True, text=True, env={**os.environ, **env})
        res[label] = json.loads(r.stdout.strip().splitlines()[-1])["seconds"]
    best = min(res.values())
    out = {"shapes": n, "edges": len(pairs), "k": k, "k_final": kf, "step": step, "fm_network_s": round(ours, 3),
           **{f"pyfm_{k}_s": round(v, 3) for k, v in res.items()}, "ratio": round(best / ours, 2)}
    print(json.dumps(out))
    if a.out:
        pathlib.Path(a.out).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
