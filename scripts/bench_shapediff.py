#!/usr/bin/env python3
"""Benchmark fm-shapediff against pyFM 1.3.1's shape differences on the same inputs (issue 22).

FAUST 6890 tr_reg_000 -> tr_reg_010 (other subject), spectra k = 150 from fm-eigs, the identity
point map (the registrations correspond vertex to vertex). Per job, (a) one fm-shapediff process
(read the spectra and the map, compute, write SD.npz) against (b) pyFM in a child process, timed
from np.load of the same files to np.savez of the result (Python start-up and imports NOT
counted, which favours pyFM; for "semican" pyFM's cotangent_weights of shape 2 is inside the
timing, as fm-shapediff builds W2 from the mesh). pyFM runs with BLAS pinned to one thread and
unpinned; the faster is quoted. Best of --repeat runs each.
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

from bench_results import write_result

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release"
SHARED = ROOT.parent / "shared" / "data"

PYFM_SNIPPET = r"""
import sys, time, json, numpy as np, scipy.sparse as sp, warnings
warnings.filterwarnings("ignore")
from pyFM.mesh import TriMesh, laplacian
from pyFM.spectral.shape_difference import compute_SD, area_SD, conformal_SD
s1, s2, mpath, mode, k1, out, rep = sys.argv[1:8]
k1 = int(k1)
best = 1e9
for _ in range(int(rep)):
    t = time.perf_counter()
    ms = []
    for p in (s1, s2):
        z = np.load(p)
        m = TriMesh(z["vertices"], z["faces"])
        m.eigenvalues, m.eigenvectors, m.mass = z["evals"], z["evecs"], sp.diags(z["mass"])
        ms.append(m)
    if mode == "fmap":
        c = np.load(mpath)
        a, co = area_SD(c), conformal_SD(c, ms[0].eigenvalues, ms[1].eigenvalues)
    else:
        if mode == "semican":
            ms[1].stiffness = laplacian.cotangent_weights(ms[1].vertices, ms[1].faces)
        a, co = compute_SD(ms[0], ms[1], k1=k1, p2p=np.load(mpath), SD_type=mode)
    np.savez(out, area=a, conformal=co)
    best = min(best, time.perf_counter() - t)
print(json.dumps(best))
"""


def time_ours(args, rep):
    best = 1e9
    for _ in range(rep):
        t = time.perf_counter()
        subprocess.run([str(BIN / "fm-shapediff"), *map(str, args)], check=True, capture_output=True)
        best = min(best, time.perf_counter() - t)
    return best


def time_pyfm(argv, rep):
    res = []
    base = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    for env in (dict(base, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1"), base):
        r = subprocess.run([sys.executable, "-c", PYFM_SNIPPET, *map(str, argv), str(rep)], check=True, capture_output=True, env=env)
        res.append(json.loads(r.stdout))
    return min(res)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    if not (SHARED / "faust_6890").exists():
        print("../shared/data missing: nothing to benchmark", file=sys.stderr)
        return []
    rows = []
    with tempfile.TemporaryDirectory() as td:
        d = pathlib.Path(td)
        s = []
        for name in ("tr_reg_000", "tr_reg_010"):
            p = d / f"{name}.npz"
            subprocess.run([str(BIN / "fm-eigs"), str(SHARED / "faust_6890" / f"{name}.off"), "-k", "150", "-o", str(p), "-q"], check=True)
            s.append(p)
        p2p = d / "p2p.npy"
        np.save(p2p, np.arange(6890, dtype=np.int64))
        a, b = np.load(s[0]), np.load(s[1])
        c = d / "C.npy"
        np.save(c, b["evecs"].T @ (b["mass"][:, None] * a["evecs"][:, :50]))
        o = d / "sd.npz"
        jobs = [
            ("from C12 150x50", [s[0], s[1], c, "-o", o], [s[0], s[1], c, "fmap", 50, o]),
            ("compute_SD spectral k1=50", [s[0], s[1], "--p2p", p2p, "-k", 50, "-o", o, "-q"], [s[0], s[1], p2p, "spectral", 50, o]),
            ("compute_SD semican k1=50", [s[0], s[1], "--p2p", p2p, "-k", 50, "--type", "semican", "-o", o], [s[0], s[1], p2p, "semican", 50, o]),
        ]
        for job, ours_args, py_args in jobs:
            t_ours = time_ours(ours_args, args.repeat)
            t_py = time_pyfm(py_args, args.repeat)
            rows.append(("FAUST 6890 000 -> 010, k=150", job, t_ours, t_py))
            print(f"{job:28s} fm-shapediff {t_ours*1e3:8.1f} ms   pyFM {t_py*1e3:8.1f} ms   ratio {t_py/t_ours:6.1f}x", flush=True)
    md = ["| case | job | fm-shapediff (ms) | pyFM (ms) | pyFM / ours |", "|---|---|---|---|---|"]
    md += [f"| {n} | {j} | {o * 1e3:.1f} | {p * 1e3:.1f} | {p / o:.1f}x |" for n, j, o, p in rows]
    write_result("bench-shapediff", [dict(case=n, job=j, ours_ms=round(o * 1e3, 2), pyfm_ms=round(p * 1e3, 2), ratio=round(p / o, 2)) for n, j, o, p in rows], markdown="\n".join(md))
    return rows


if __name__ == "__main__":
    main()
