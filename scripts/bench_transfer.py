#!/usr/bin/env python3
"""Benchmark fm-transfer against pyFM on the same inputs (issue 6).

For each case the same work is done by (a) one fm-transfer process (read the spectra and the
map, transfer, write the result) and (b) pyFM in this process, timed from np.load of the same
files to np.save of the result (Python start-up and imports are NOT counted for pyFM, which
favours pyFM). pyFM runs with OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 in a child process, and
unpinned; the faster of the two is quoted. Best of --repeat runs each.

Cases: FAUST tr_reg_000/001 (6890 vertices, spectra with k=100 from pyFM, ground-truth C12) and a
synthetic 50000-vertex pair with k=200 (random M-orthonormal-free bases: timing only).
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
BIN = ROOT / "target" / "release" / "fm-transfer"
SHARED = ROOT.parent / "shared" / "data"

PYFM_SNIPPET = r"""
import sys, time, json, numpy as np, scipy.sparse as sp, warnings
warnings.filterwarnings("ignore")
from pyFM.mesh import TriMesh
from pyFM.functional import FunctionalMapping
s1, s2, cpath, fpath, mode, out, rep = sys.argv[1:8]
best = 1e9
for _ in range(int(rep)):
    t = time.perf_counter()
    if mode == "invert":
        np.save(out, np.linalg.pinv(np.load(cpath)))
    else:
        a, b = np.load(s1), np.load(s2)
        ms = []
        for z in (a, b):
            m = TriMesh(z["vertices"], z["faces"])
            m.eigenvalues, m.eigenvectors, m.mass = z["evals"], z["evecs"], sp.diags(z["mass"])
            ms.append(m)
        fm = FunctionalMapping(ms[0], ms[1])
        fm.FM_12 = np.load(cpath)
        if mode == "labels":
            l1 = np.load(fpath)
            cl = np.unique(l1)
            soft = fm.transfer((l1[:, None] == cl[None, :]).astype(float))
            np.save(out, cl[np.argmax(soft, axis=1)])
        elif mode == "p2p":
            p = np.load(cpath).astype(np.int64)
            np.save(out, np.load(fpath)[p])
        else:
            np.save(out, fm.transfer(np.load(fpath)))
    best = min(best, time.perf_counter() - t)
print(json.dumps(best))
"""


def time_ours(args, rep):
    best = 1e9
    for _ in range(rep):
        t = time.perf_counter()
        subprocess.run([str(BIN), *map(str, args)], check=True, capture_output=True)
        best = min(best, time.perf_counter() - t)
    return best


def time_pyfm(argv, rep):
    res = []
    base = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    for env in (dict(base, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1"), base):
        r = subprocess.run([sys.executable, "-c", PYFM_SNIPPET, *map(str, argv), str(rep)],
                           check=True, capture_output=True, env=env)
        res.append(json.loads(r.stdout))
    return min(res)


def faust_case(d):
    from pyFM.mesh import TriMesh

    sp = []
    for name in ("tr_reg_000", "tr_reg_001"):
        m = TriMesh.load(str(SHARED / "faust_6890" / f"{name}.off"))
        m.process(k=100, verbose=False)
        p = d / f"{name}.npz"
        np.savez(p, evals=m.eigenvalues, evecs=m.eigenvectors, mass=m.mass.diagonal(),
                 vertices=m.vertices, faces=m.faces.astype(np.int64))
        sp.append(p)
    a, b = np.load(sp[0]), np.load(sp[1])
    np.save(d / "C.npy", b["evecs"].T @ (b["mass"][:, None] * a["evecs"]))
    return sp, a["vertices"]


def synthetic_case(d, n=50000, k=200):
    rng = np.random.default_rng(0)
    paths = []
    verts = rng.standard_normal((n, 3))
    faces = rng.integers(0, n, size=(2 * n, 3))
    for i in range(2):
        p = d / f"syn{i}.npz"
        np.savez(p, evals=np.arange(k, dtype=float), evecs=rng.standard_normal((n, k)) / np.sqrt(n),
                 mass=np.full(n, 1.0 / n), vertices=verts, faces=faces)
        paths.append(p)
    np.save(d / "Csyn.npy", rng.standard_normal((k, k)))
    return paths, verts


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as td:
        d = pathlib.Path(td)
        cases = []
        if (SHARED / "faust_6890").exists():
            cases.append(("FAUST 6890, k=100", *faust_case(d), d / "C.npy"))
        cases.append(("synthetic 50000, k=200", *synthetic_case(d), d / "Csyn.npy"))
        for name, (s1, s2), verts, c in cases:
            f = d / "F.npy"
            np.save(f, verts)
            y = (verts[:, 1] - verts[:, 1].min()) / np.ptp(verts[:, 1])
            lab = d / "L.npy"
            np.save(lab, np.minimum((y * 10).astype(np.int64), 9))
            p2p = d / "p2p.npy"
            np.save(p2p, np.random.default_rng(1).integers(0, len(verts), len(verts)))
            o = d / "o.npy"
            jobs = [
                ("functions d=3", [s1, s2, "--fmap", c, f, "-o", o], [s1, s2, c, f, "fmap", o]),
                ("labels L=10", [s1, s2, "--fmap", c, "--labels", lab, "-o", o], [s1, s2, c, lab, "labels", o]),
                ("p2p functions", [s1, s2, "--p2p", p2p, f, "-o", o], [s1, s2, p2p, f, "p2p", o]),
                ("invert", ["--invert", c, "-o", o, "-q"], [s1, s2, c, f, "invert", o]),
            ]
            for job, ours_args, py_args in jobs:
                t_ours = time_ours(ours_args, args.repeat)
                t_py = time_pyfm(py_args, args.repeat)
                rows.append((name, job, t_ours, t_py))
                print(f"{name:24s} {job:15s} fm-transfer {t_ours*1e3:8.1f} ms   pyFM {t_py*1e3:8.1f} ms   "
                      f"ratio {t_py/t_ours:6.1f}x", flush=True)
    md = ["| case | job | fm-transfer (ms) | pyFM (ms) | pyFM / ours |", "|---|---|---|---|---|"]
    md += [f"| {n} | {j} | {o * 1e3:.1f} | {p * 1e3:.1f} | {p / o:.1f}x |" for n, j, o, p in rows]
    write_result("bench-transfer", [dict(case=n, job=j, ours_ms=round(o * 1e3, 2), pyfm_ms=round(p * 1e3, 2),
                                         ratio=round(p / o, 2)) for n, j, o, p in rows], markdown="\n".join(md))
    return rows


if __name__ == "__main__":
    main()
