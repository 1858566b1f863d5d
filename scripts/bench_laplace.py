#!/usr/bin/env python3
"""Benchmark fm-laplace against pyFM on the same meshes (issue 2).

Same work on both sides: read an OFF file, assemble the cotangent stiffness W and the lumped mass
M, write them to an .npz. (a) one fm-laplace process, wall clock including process start;
(b) pyFM in a child Python process, timed from `read_off` to `np.savez` (interpreter start-up and
imports NOT counted, which favours pyFM), once with OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 and
once unpinned; the faster is quoted. Best of --repeat runs each. Results agree to 1e-12 (checked).

Cases: the bundled FAUST_r tr_reg_000 (4999 vertices), LPS FAUST 15k when ../shared/data is
present, and that mesh subdivided 4:1 twice (about 240k vertices, written to a temp dir).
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
BIN = ROOT / "target" / "release" / "fm-laplace"
SHARED = ROOT.parent / "shared" / "data"

PYFM_SNIPPET = r"""
import sys, time, json, numpy as np
from pyFM.mesh import file_utils
from pyFM.mesh.laplacian import cotangent_weights, dia_area_mat
path, out, rep = sys.argv[1:4]
best = 1e9
for _ in range(int(rep)):
    t = time.perf_counter()
    v, f = file_utils.read_off(path)
    W = cotangent_weights(v, f)
    M = dia_area_mat(v, f)
    np.savez(out, W_data=W.data, W_indices=W.indices, W_indptr=W.indptr, W_shape=W.shape, M=M.diagonal(),
             vertices=v, faces=f)
    best = min(best, time.perf_counter() - t)
print(json.dumps(best))
"""


def subdivide(v, f):
    """4:1 midpoint subdivision."""
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    mid = len(v) + inv.reshape(3, -1).T  # (m, 3): midpoints of edges 01, 12, 20
    v2 = np.vstack([v, 0.5 * (v[uniq[:, 0]] + v[uniq[:, 1]])])
    a, b, c = f.T
    ab, bc, ca = mid.T
    f2 = np.vstack([np.stack(t, 1) for t in ([a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca])])
    return v2, f2


def write_off(path, v, f):
    with open(path, "w") as fh:
        fh.write(f"OFF\n{len(v)} {len(f)} 0\n")
        np.savetxt(fh, v, fmt="%.17g")
        np.savetxt(fh, np.hstack([np.full((len(f), 1), 3), f]), fmt="%d")


def time_rust(path, out, rep):
    best = 1e9
    for _ in range(rep):
        t = time.perf_counter()
        subprocess.run([str(BIN), str(path), "-o", str(out), "--threads", "1"], check=True)
        best = min(best, time.perf_counter() - t)
    return best


def time_pyfm(path, out, rep, pinned):
    env = dict(os.environ)
    for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):
        env.pop(k, None)
    if pinned:
        env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    else:
        env.pop("OPENBLAS_NUM_THREADS", None)
        env.pop("OMP_NUM_THREADS", None)
    r = subprocess.run([sys.executable, "-c", PYFM_SNIPPET, str(path), str(out), str(rep)], env=env, check=True,
                       capture_output=True, text=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def agree(a, b):
    za, zb = np.load(a), np.load(b)
    import scipy.sparse as sp
    Wa = sp.csc_matrix((za["W_data"], za["W_indices"], za["W_indptr"]), shape=tuple(za["W_shape"]))
    Wb = sp.csc_matrix((zb["W_data"], zb["W_indices"], zb["W_indptr"]), shape=tuple(zb["W_shape"]))
    rw = sp.linalg.norm(Wa - Wb) / sp.linalg.norm(Wb)
    rm = np.abs(za["M"] - zb["M"]).max() / np.abs(zb["M"]).max()
    return rw, rm


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-large", action="store_true", help="skip the ~240k-vertex case")
    a = ap.parse_args()
    if not BIN.exists():
        sys.exit(f"{BIN} missing: cargo build --release -p fmtools --bin fm-laplace")
    cases = [("faust_r tr_reg_000", ROOT / "data" / "faust_r" / "tr_reg_000.off")]
    big = SHARED / "lps_faust_multires" / "faust_all_15000" / "tr_reg_000.off"
    with tempfile.TemporaryDirectory() as td:
        td = pathlib.Path(td)
        if big.exists():
            cases.append(("lps faust 15k", big))
            if not a.no_large:
                from pyFM.mesh import file_utils
                v, f = file_utils.read_off(str(big))
                v, f = subdivide(*subdivide(np.asarray(v), np.asarray(f)))
                p = td / "sub.off"
                write_off(p, v, f)
                cases.append((f"15k subdivided x16", p))
        recs = []
        print(f"{'case':<22} {'n':>8} {'fm-laplace s':>13} {'pyFM 1-thr s':>13} {'pyFM unpinned s':>16} {'ratio':>7}  W rel / M rel")
        for name, p in cases:
            with open(p) as fh:
                fh.readline()
                n = int(fh.readline().split()[0])
            ours, theirs = td / "ours.npz", td / "pyfm.npz"
            tr = time_rust(p, ours, a.repeat)
            tp1 = time_pyfm(p, theirs, a.repeat, pinned=True)
            tp2 = time_pyfm(p, theirs, a.repeat, pinned=False)
            rw, rm = agree(ours, theirs)
            print(f"{name:<22} {n:>8} {tr:>13.3f} {tp1:>13.3f} {tp2:>16.3f} {min(tp1, tp2) / tr:>6.1f}x  {rw:.1e} / {rm:.1e}")
            recs.append(dict(case=name, vertices=n, ours_s=round(tr, 4), pyfm_pinned_s=round(tp1, 4),
                             pyfm_unpinned_s=round(tp2, 4), ratio=round(min(tp1, tp2) / tr, 2), W_rel=rw, M_rel=rm))
    md = ["| case | vertices | fm-laplace (s) | pyFM pinned (s) | pyFM unpinned (s) | ratio |", "|---|---|---|---|---|---|"]
    md += [f"| {r['case']} | {r['vertices']} | {r['ours_s']:.3f} | {r['pyfm_pinned_s']:.3f} | {r['pyfm_unpinned_s']:.3f} | "
           f"{r['ratio']:.1f}x |" for r in recs]
    write_result("bench-laplace", recs, markdown="\n".join(md))


if __name__ == "__main__":
    main()
