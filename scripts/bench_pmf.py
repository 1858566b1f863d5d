"""Benchmark fm-pmf and fm-geodesic: wall time and peak memory (max RSS of the process) at
n = 5k (FAUST_r pair, 4999/5000 vertices: samples mode) and n = 7k (FAUST 6890 pair: full mode,
a permutation), with the mean geodesic error before / after against the ground truth. The input
map is the nearest-neighbour map of a pyFM WKS functional map (scripts/pmf_noisy_map.py; not
timed). pyFM has no PMF; for geodesics the baseline is pyFM's pure-Python heat method
(`TriMesh.geodesic_matrix(method="heat_pure")`, all pairs), timed single-threaded
(OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1) and with default threads, the faster quoted.

    python scripts/bench_pmf.py [--quick] [--no-pyfm] [--threads N]
"""
import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

from bench_results import write_result

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = ROOT / "target" / "release"
SHARED = ROOT.parent / "shared" / "data"
sys.path.insert(0, str(ROOT / "scripts"))


def timed(args, env=None):
    """Run a command; return (seconds, peak RSS in MB). The peak is measured by /usr/bin/time
    (GNU time, %M): Python's own wait4 rusage would include the forked copy of this (large)
    Python process before exec."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as tf:
        t = time.perf_counter()
        r = subprocess.run(["/usr/bin/time", "-o", tf.name, "-f", "%M"] + list(args), stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, env=env)
        dt = time.perf_counter() - t
        if r.returncode != 0:
            raise RuntimeError(f"{args} failed: {r.stderr.decode()}")
        kb = float(open(tf.name).read().split()[-1])
    return dt, kb / 1024.0


def load_off(p):
    tok = open(p).read().split()
    nv, nf = int(tok[1]), int(tok[2])
    v = np.array(tok[4:4 + 3 * nv], float).reshape(nv, 3)
    f = np.array(tok[4 + 3 * nv:4 + 3 * nv + 4 * nf], int).reshape(nf, 4)[:, 1:]
    return v, f


def sqrt_area(p):
    v, f = load_off(p)
    return np.sqrt(0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())


def pyfm_geodesic_time(mesh, single):
    code = (
        "import time, warnings; warnings.simplefilter('ignore')\n"
        "from pyFM.mesh import TriMesh\n"
        f"m = TriMesh.load({str(mesh)!r}); m.process(k=0)\n"
        "t = time.perf_counter(); D = m.geodesic_matrix(method='heat_pure', batch_size=500)\n"
        "print(time.perf_counter() - t)\n"
    )
    env = dict(os.environ)
    for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):
        env.pop(k, None)
    if single:
        env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, env=env, text=True, check=True)
    return float(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="only the 7k case, no pyFM baseline")
    ap.add_argument("--no-pyfm", action="store_true")
    ap.add_argument("--threads", type=int, default=0, help="fm-* --threads (0 = all cores)")
    a = ap.parse_args()
    from pmf_noisy_map import noisy_map

    warnings.simplefilter("ignore", DeprecationWarning)
    cases = [("7k", SHARED / "faust_6890", "tr_reg_000", "tr_reg_001")]
    if not a.quick:
        cases.insert(0, ("5k", SHARED / "faust_r_5k", "tr_reg_000", "tr_reg_001"))
    rows = []
    with tempfile.TemporaryDirectory() as td:
        td = pathlib.Path(td)
        for name, folder, A, B in cases:
            m1, m2 = folder / f"{A}.off", folder / f"{B}.off"
            p0 = noisy_map(str(m1), str(m2))
            np.save(td / "p0.npy", p0)
            th = ["--threads", str(a.threads)]
            # Geodesics of mesh 1 (all pairs) for the errors, and timed.
            tg, mg = timed([str(BIN / "fm-geodesic"), str(m1), "--all", "--f32", "-o", str(td / "D.npy")] + th)
            D = np.load(td / "D.npy")
            tp, mp = timed([str(BIN / "fm-pmf"), str(m1), str(m2), str(td / "p0.npy"), "-o", str(td / "p.npy"),
                            "--report", str(td / "r.json")] + th)
            p = np.load(td / "p.npy")
            rep = json.load(open(td / "r.json"))
            sa = sqrt_area(m1)
            if name == "7k":
                gt1 = gt2 = np.arange(len(p))
            else:  # .vts ground truth: (A.vts[i], B.vts[i]) correspond (1-based)
                gt1 = np.loadtxt(folder / "corres" / f"{A}.vts", dtype=int) - 1
                gt2 = np.loadtxt(folder / "corres" / f"{B}.vts", dtype=int) - 1
            e0 = D[p0[gt2], gt1].mean() / sa
            e1 = D[p[gt2], gt1].mean() / sa
            row = dict(case=name, n1=int(rep["n1"]), n2=int(rep["n2"]), mode=rep["mode"], points=rep["points"],
                       bijective=rep["bijective"], pmf_s=round(tp, 2), pmf_peak_mb=round(mp),
                       pmf_geodesic_s=round(rep["seconds_geodesic"], 2), pmf_iter_s=round(rep["seconds_pmf"], 2),
                       err_in=round(float(e0), 4), err_out=round(float(e1), 4),
                       geod_all_s=round(tg, 2), geod_all_peak_mb=round(mg))
            if not (a.quick or a.no_pyfm):
                t1 = pyfm_geodesic_time(m1, True)
                t2 = pyfm_geodesic_time(m1, False)
                row["pyfm_geod_all_s"] = round(min(t1, t2), 2)
                row["geod_speedup"] = round(min(t1, t2) / tg, 1)
            rows.append(row)
            print(json.dumps(row), flush=True)
    table = []
    print()
    print("| case | n1 / n2 | mode | fm-pmf time | peak RSS | of which geodesics | error in -> out | fm-geodesic --all | pyFM heat_pure | speed-up |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        table.append(f"| {r['case']} | {r['n1']} / {r['n2']} | {r['mode']} ({r['points']} pts) | {r['pmf_s']} s | {r['pmf_peak_mb']} MB | "
              f"{r['pmf_geodesic_s']} s | {r['err_in']} -> {r['err_out']} | {r['geod_all_s']} s ({r['geod_all_peak_mb']} MB) | "
              f"{r.get('pyfm_geod_all_s', '-')} s | {r.get('geod_speedup', '-')}x |")
        print(table[-1])
    write_result("bench-pmf", rows, markdown="\n".join(
        ["| case | n1 / n2 | mode | fm-pmf time | peak RSS | of which geodesics | error in -> out | fm-geodesic --all | pyFM heat_pure | speed-up |",
         "|---|---|---|---|---|---|---|---|---|---|"] + table))


if __name__ == "__main__":
    main()
