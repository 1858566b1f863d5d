#!/usr/bin/env python3
"""Benchmark fm-descriptors + fm-solve against pyFM 1.3.1 on the same inputs, in the same run.

For FAUST_r pairs: spectra (200 eigenpairs) are computed once with pyFM and written as fm-eigs
.npz files, so both sides start from identical eigenpairs. Timed:
  * descriptors: pyFM compute_spectral_descriptors vs two fm-descriptors runs (process wall time);
  * solve: pyFM FunctionalMapping.fit vs one fm-solve run (process wall time, which includes
    reading the inputs; the solver's own time is printed too), same weights.
pyFM is timed with OPENBLAS_NUM_THREADS=1/OMP_NUM_THREADS=1 (set before numpy is imported) and
unpinned (in a subprocess); the faster is quoted. Median of --repeat runs.

Usage: .venv/bin/python scripts/bench_solve.py [--pairs N] [--repeat R]
"""
import argparse
import json
import os
import pathlib
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from bench_results import write_result

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release"
SHARED = ROOT.parent / "shared" / "data" / "faust_r_5k"
sys.path.insert(0, str(ROOT / "tests" / "python"))

CONFIGS = [
    # name, preprocess kwargs, fit kwargs, fm-descriptors args, fm-solve args
    ("pyFM defaults (WKS 100, K=50, w_orient=0)", dict(n_descr=100, descr_type="WKS", subsample_step=1),
     dict(K=50), [], ["-k", "50", "--w-orient", "0"]),
    ("README weights (WKS 100/2, K=50, 1/0.1/1/1)", dict(n_descr=100, descr_type="WKS", subsample_step=2),
     dict(K=50, w_descr=1, w_lap=0.1, w_dcomm=1, w_orient=1), ["--subsample-step", "2"],
     ["-k", "50", "--w-descr", "1", "--w-lap", "0.1", "--w-dcomm", "1", "--w-orient", "1"]),
]


def pyfm_times(specs, repeat):
    """Run in this process (thread env decided by the caller): returns per-config timings."""
    from pyfm_solve_common import pyfm_mesh
    from pyFM.functional import FunctionalMapping

    out = []
    for s1, s2 in specs:
        m1, m2 = pyfm_mesh(s1), pyfm_mesh(s2)
        row = []
        for _, pre, fit, _, _ in CONFIGS:
            td, tf, cf = [], [], []
            for _ in range(repeat):
                fm = FunctionalMapping(m1, m2)
                t = time.perf_counter()
                fm.compute_spectral_descriptors(**pre)
                td.append(time.perf_counter() - t)
                t, c = time.perf_counter(), time.process_time()
                fm.fit(**fit)
                tf.append(time.perf_counter() - t)
                cf.append(time.process_time() - c)
            row.append((statistics.median(td), statistics.median(tf), statistics.median(cf)))
        out.append(row)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pyfm-child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.pyfm_child:
        specs = json.loads(a.pyfm_child)
        print(json.dumps(pyfm_times(specs, a.repeat)))
        return
    from pyfm_solve_common import pyfm_spectrum

    pairs = [l.split() for l in (SHARED / "pairs_shared.txt").read_text().splitlines() if l.strip()][: a.pairs]
    specs = [(pyfm_spectrum(SHARED / f"{p}.off", 200), pyfm_spectrum(SHARED / f"{q}.off", 200)) for p, q in pairs]
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    py = {}
    for label, extra in [("1 thread", {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}), ("unpinned", {})]:
        e = dict(env)
        e.pop("OPENBLAS_NUM_THREADS", None)
        e.pop("OMP_NUM_THREADS", None)
        e.update(extra)
        r = subprocess.run([sys.executable, __file__, "--repeat", str(a.repeat), "--pyfm-child", json.dumps(specs)],
                           env=e, capture_output=True, text=True, check=True)
        py[label] = json.loads(r.stdout.strip().splitlines()[-1])
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench_solve_"))
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    recs = []
    for pi, ((p, q), (s1, s2)) in enumerate(zip(pairs, specs)):
        for ci, (name, _, _, dargs, sargs) in enumerate(CONFIGS):
            d1, d2, c = tmp / "d1.npy", tmp / "d2.npy", tmp / "C.npy"
            td, ts, tin, tc = [], [], [], []
            for _ in range(a.repeat):
                t = time.perf_counter()
                subprocess.run([str(BIN / "fm-descriptors"), s1, "-o", str(d1), *dargs], check=True)
                subprocess.run([str(BIN / "fm-descriptors"), s2, "-o", str(d2), *dargs], check=True)
                td.append(time.perf_counter() - t)
                t, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
                subprocess.run([str(BIN / "fm-solve"), s1, s2, "--descr1", str(d1), "--descr2", str(d2),
                                "--report", str(tmp / "r.json"), "-o", str(c), *sargs], check=True)
                ts.append(time.perf_counter() - t)
                c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                tc.append(c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime)
                tin.append(json.loads((tmp / "r.json").read_text())["seconds"])
            rep = json.loads((tmp / "r.json").read_text())
            pd = min(py[l][pi][ci][0] for l in py)
            pf = min(py[l][pi][ci][1] for l in py)
            md, ms, mi = statistics.median(td), statistics.median(ts), statistics.median(tin)
            print(f"{p}-{q} | {name}")
            print(f"  descriptors: pyFM {pd*1e3:7.1f} ms   ours {md*1e3:7.1f} ms   ratio {pd/md:5.1f}x")
            print(f"  solve:       pyFM {pf*1e3:7.1f} ms   ours {ms*1e3:7.1f} ms (solver {mi*1e3:.1f} ms, "
                  f"{rep['iterations']} it, rank {rep['rank']})   ratio {pf/ms:5.1f}x (solver only {pf/mi:5.1f}x)")
            pc = min(py[l][pi][ci][2] for l in py)
            mc = statistics.median(tc)
            print(f"  solve CPU time: pyFM {pc*1e3:7.1f} ms   ours {mc*1e3:7.1f} ms   ratio {pc/mc:5.1f}x")
            print("  pyFM fit 1 thread / unpinned: " + " / ".join(f"{py[l][pi][ci][1]*1e3:.1f} ms" for l in py))
            recs.append(dict(pair=f"{p}-{q}", config=name, pyfm_fit_ms=round(pf * 1e3, 1), ours_ms=round(ms * 1e3, 1),
                             solver_ms=round(mi * 1e3, 1), iterations=rep["iterations"], rank=rep["rank"],
                             ratio=round(pf / ms, 2), ratio_solver=round(pf / mi, 2),
                             pyfm_descr_ms=round(pd * 1e3, 1), ours_descr_ms=round(md * 1e3, 1),
                             pyfm_cpu_ms=round(pc * 1e3, 1), ours_cpu_ms=round(mc * 1e3, 1)))
    md = ["| pair | config | pyFM fit (ms) | fm-solve process (ms) | solver only (ms) | iterations / rank | ratio (process / solver) |",
          "|---|---|---|---|---|---|---|"]
    md += [f"| {r['pair']} | {r['config']} | {r['pyfm_fit_ms']} | {r['ours_ms']} | {r['solver_ms']} | {r['iterations']} / {r['rank']} | "
           f"{r['ratio']:.1f}x / {r['ratio_solver']:.1f}x |" for r in recs]
    write_result("bench-solve", recs, markdown="\n".join(md))


if __name__ == "__main__":
    main()
