#!/usr/bin/env python3
"""`make bench-ch3`: the chapter 3 solvers (issue 24) and fm-search (issue 25), timed on FAUST
pairs, and the Stiefel-product problem of fm-jointdiag against pymanopt 2.2.1 in the same run.

Pairs: the bundled FAUST_r tr_reg_000 <- tr_reg_001 (~5k vertices, .vts ground truth) and, when
`../shared/data/faust_6890` is present, FAUST 6890 tr_reg_000 <- tr_reg_001 (identity ground
truth). Spectra: fm-eigs -k 100, outside the timings. Input functions: heat kernels
k_t(x, l) = sum_i exp(-lambda_i t) phi_i(x) phi_i(l) at farthest-point landmarks (the same
template points on both shapes), t = 1 / lambda_20 of shape 1. Each tool is one process, timed
wall clock from start to exit (reading and writing included), best of --repeat runs; the error
column is fm-eval's mean geodesic error x100 of the tool's point map.

pymanopt row: min tr(P^T L1 P) + tr(Q^T L2 Q) + mu ||P^T A - Q^T B||^2 on St(60, 20)^2 with the
FAUST_r pair's eigenvalues (over lambda_60) and A, B (unit columns) from 50 landmark kernels;
fm-jointdiag on synthetic spectra whose eigenvectors are the identity (so that its A, B are exactly
these), Riemannian CG, against pymanopt's ConjugateGradient (numpy backend, explicit gradient) in
this process from the same start, both to gradient norm 1e-6; pymanopt timed in-process (imports outside the timing) with
numpy's default BLAS threads: the matrices are 60 x 20, below the size where BLAS threads run,
so pinning BLAS to one thread does not change its time.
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


def tool(name):
    return str(BIN / name)


def run(args):
    subprocess.run([str(a) for a in args], check=True, stdout=subprocess.DEVNULL)


def timed(args, repeat):
    best = 1e9
    for _ in range(repeat):
        t = time.perf_counter()
        run(args)
        best = min(best, time.perf_counter() - t)
    return best


def fps(v, n):
    idx = [0]
    d = np.linalg.norm(v - v[0], axis=1)
    for _ in range(n - 1):
        i = int(np.argmax(d))
        idx.append(i)
        d = np.minimum(d, np.linalg.norm(v - v[i], axis=1))
    return np.array(idx)


def kernels(s, lms, t):
    phi, lam = s["evecs"], s["evals"]
    return phi @ (np.exp(-lam * t)[:, None] * phi[lms].T)


def error(mesh1, p, gt):
    out = subprocess.run([tool("fm-eval"), "-q", str(mesh1), str(p), "--gt", *map(str, gt)], check=True, capture_output=True, text=True).stdout
    return 100 * json.loads(out)["mean"]


def pair_rows(name, m1, m2, gt, gt_pts, d, repeat):
    """gt_pts(n) -> (landmarks on shape 1, the same points on shape 2)."""
    s1, s2 = d / "s1.npz", d / "s2.npz"
    run([tool("fm-eigs"), m1, "-k", "100", "-o", s1, "-q"])
    run([tool("fm-eigs"), m2, "-k", "100", "-o", s2, "-q"])
    z1, z2 = np.load(s1), np.load(s2)
    t = 1.0 / z1["evals"][20]
    rows = []
    for q in (60, 6):
        l1, l2 = gt_pts(q)
        np.save(d / f"f1_{q}.npy", kernels(z1, l1, t))
        np.save(d / f"f2_{q}.npy", kernels(z2, l2, t))
    perm = np.random.default_rng(24).permutation(60)
    np.save(d / "f2_60s.npy", np.load(d / "f2_60.npy")[:, perm])
    f1, f2 = d / "f1_60.npy", d / "f2_60.npy"
    jobs = [
        ("fm-jointdiag -k 20 --k-prime 60, 60 functions", [tool("fm-jointdiag"), s1, s2, "--f1", f1, "--f2", f2, "-k", "20", "--k-prime", "60", "-o", d / "b.npz", "--p2p-out", d / "p.npy", "-q"]),
        ("fm-psc -k 30, 60 shuffled functions", [tool("fm-psc"), s1, s2, "--f1", f1, "--f2", d / "f2_60s.npy", "-k", "30", "-o", d / "c.npy", "--perm-out", d / "perm.npy", "--p2p-out", d / "p.npy", "-q"]),
        ("fm-solve --coupled -k 30, 60 functions", [tool("fm-solve"), s1, s2, "--descr1", f1, "--descr2", f2, "-k", "30", "--coupled", "--c21-out", d / "c21.npy", "-o", d / "c.npy", "-q"]),
        ("fm-mc -k 20 --k-prime 60, 6 functions", [tool("fm-mc"), s1, s2, "--f1", d / "f1_6.npy", "--f2", d / "f2_6.npy", "-k", "20", "--k-prime", "60", "-o", d / "c.npy", "--p2p-out", d / "p.npy", "-q"]),
        ("fm-search (32 candidates, K = 30)", [tool("fm-search"), s1, s2, "-o", d / "c.npy", "-q"]),
    ]
    for label, args in jobs:
        if not (BIN / pathlib.Path(args[0]).name).exists():
            print(f"bench-ch3: {args[0]} not built, skipped", file=sys.stderr)
            continue
        secs = timed(args, repeat)
        if "fm-solve" in label or "fm-search" in label:
            run([tool("fm-p2p"), s1, s2, d / "c.npy", "-o", d / "p.npy", "-q"])
        err = error(m1, d / "p.npy", gt)
        rows.append(dict(pair=name, job=label, seconds=round(secs, 3), error_x100=round(err, 2)))
        print(f"{name}: {label}: {secs:.3f} s, error {err:.2f}", file=sys.stderr)
    return rows


def pymanopt_row(d, repeat):
    import pymanopt
    from pymanopt.manifolds import Product, Stiefel
    from pymanopt.optimizers import ConjugateGradient

    z1, z2 = np.load(d / "s1.npz"), np.load(d / "s2.npz")
    kp, k, mu = 60, 20, 1.0
    l1 = z1["evals"][:kp] / z1["evals"][kp - 1]
    l2 = z2["evals"][:kp] / z2["evals"][kp - 1]
    f1, f2 = np.load(d / "f1_60.npy")[:, :50], np.load(d / "f2_60.npy")[:, :50]
    a = z1["evecs"][:, :kp].T @ (z1["mass"][:, None] * f1)
    b = z2["evecs"][:, :kp].T @ (z2["mass"][:, None] * f2)
    a /= np.linalg.norm(a, axis=0)
    b /= np.linalg.norm(b, axis=0)
    np.savez(d / "e1.npz", evals=l1, evecs=np.eye(kp), mass=np.ones(kp))
    np.savez(d / "e2.npz", evals=l2, evecs=np.eye(kp), mass=np.ones(kp))
    np.save(d / "a.npy", a)
    np.save(d / "b.npy", b)
    man = Product([Stiefel(kp, k), Stiefel(kp, k)])

    def cg(p, q):
        r = p.T @ a - q.T @ b
        return (np.sum(l1[:, None] * p * p) + np.sum(l2[:, None] * q * q) + mu * np.sum(r * r),
                2 * l1[:, None] * p + 2 * mu * a @ r.T, 2 * l2[:, None] * q - 2 * mu * b @ r.T)

    @pymanopt.function.numpy(man)
    def cost(p, q):
        return cg(p, q)[0]

    @pymanopt.function.numpy(man)
    def egrad(p, q):
        return list(cg(p, q)[1:])

    prob = pymanopt.Problem(man, cost, euclidean_gradient=egrad)
    x0 = np.eye(kp, k)
    best, ref = 1e9, None
    for _ in range(repeat):
        t = time.perf_counter()
        res = ConjugateGradient(max_iterations=20000, min_gradient_norm=1e-6, verbosity=0).run(prob, initial_point=[x0.copy(), x0.copy()])
        best = min(best, time.perf_counter() - t)
        ref = float(res.cost)
    ours_args = [tool("fm-jointdiag"), d / "e1.npz", d / "e2.npz", "--f1", d / "a.npy", "--f2", d / "b.npy", "-k", str(k), "--k-prime", str(kp),
                 "--no-normalize", "--solver", "cg", "--gtol", "1e-6", "--max-iter", "20000", "-o", d / "jd.npz", "--report", d / "jd.json", "-q"]
    ours = timed(ours_args, repeat)
    obj = json.loads((d / "jd.json").read_text())
    ours_f = obj.get("energy", obj.get("objective"))
    if isinstance(ours_f, (list, dict)):
        ours_f = ours_f[0] if isinstance(ours_f, list) else ours_f.get("total")
    return dict(job="St(60,20)^2 trace energy, CG to |grad| 1e-6", ours_s=round(ours, 3), pymanopt_s=round(best, 3),
                ratio=round(best / ours, 2), ours_objective=ours_f, pymanopt_objective=ref)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = pathlib.Path(tmp)
        fr = ROOT / "data" / "faust_r"
        va = np.loadtxt(fr / "corres" / "tr_reg_000.vts", dtype=int) - 1
        vb = np.loadtxt(fr / "corres" / "tr_reg_001.vts", dtype=int) - 1

        def gt_r(q):
            z = np.load(d / "s1.npz")
            j = fps(z["vertices"][va], q)
            return va[j], vb[j]

        rows += pair_rows("FAUST_r 000<-001", fr / "tr_reg_000.off", fr / "tr_reg_001.off", [fr / "corres/tr_reg_000.vts", fr / "corres/tr_reg_001.vts"], gt_r, d, a.repeat)
        # The pymanopt problem uses the FAUST_r pair's spectra and functions.
        try:
            man = pymanopt_row(d, a.repeat)
        except ImportError:
            man = None
            print("bench-ch3: pymanopt not installed (make venv), its row skipped", file=sys.stderr)
        f6 = SHARED / "faust_6890"
        if (f6 / "tr_reg_001.off").exists():
            d6 = d / "f6"
            d6.mkdir()

            def gt_6(q):
                j = fps(np.load(d6 / "s1.npz")["vertices"], q)
                return j, j

            rows += pair_rows("FAUST 6890 000<-001", f6 / "tr_reg_000.off", f6 / "tr_reg_001.off", ["identity"], gt_6, d6, a.repeat)
        else:
            print(f"bench-ch3: {f6} not present, FAUST 6890 rows skipped", file=sys.stderr)
    md = ["| pair | job | seconds | error x100 |", "|---|---|---:|---:|"]
    md += [f"| {r['pair']} | {r['job']} | {r['seconds']:.3f} | {r['error_x100']:.2f} |" for r in rows]
    if man:
        md += ["", "| problem | fm-jointdiag s | pymanopt s | ratio | objective (ours / pymanopt) |", "|---|---:|---:|---:|---|",
               f"| {man['job']} | {man['ours_s']:.3f} | {man['pymanopt_s']:.3f} | {man['ratio']:.2f} | {man['ours_objective']} / {man['pymanopt_objective']:.10g} |"]
    write_result("bench-ch3", dict(pairs=rows, pymanopt=man), markdown="\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
