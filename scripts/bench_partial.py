#!/usr/bin/env python3
"""bench-partial: fm-partial (course 4.1) against fm-solve + fm-zoomout from the same WKS
descriptors on real partial data: the SHREC'16 cuts cat pair and the 10 PFARM partial humans
against the SMPL null shape (../shared/data). Per pair: vertex counts, area ratio, mean
geodesic error x100 on the full shape (fm-eval, ground truth the dataset's .map), and the time of
each method. Writes out/bench_partial.json and prints a table.

Pipeline (both methods): fm-eigs -k 130 on both shapes; WKS over one band of eigenvalues
(the full shape's first 128, the part's first 128 x area ratio, Weyl); fm-partial -k 90
--outer 2; fm-solve -k 30 then fm-zoomout --k-final 90.
"""
import argparse, json, os, subprocess, sys, tempfile, time
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release")
DATA = os.path.join(ROOT, "..", "shared", "data")


def run(tool, *args):
    t = time.perf_counter()
    p = subprocess.run([os.path.join(BIN, tool), *map(str, args), "-q"], capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"{tool} failed: {p.stderr.strip()}")
    return time.perf_counter() - t, p.stdout


def pairs():
    d = os.path.join(DATA, "shrec16_partial_dpfm_example")
    yield "shrec16 cat1", os.path.join(d, "shapes", "cuts-cat.off"), os.path.join(d, "shapes", "cuts-cat1.off"), os.path.join(d, "maps", "cuts-cat1_cuts-cat.map")
    d = os.path.join(DATA, "pfarm_partial")
    full = os.path.join(d, "shapes", "smpl-base-neutro.off")
    for cut in (1, 2):
        for s in ("13-2", "19-tr-scan-094", "20-michael5", "SPRING0028", "victoria12"):
            name = f"cut-{cut}--{s}"
            yield f"pfarm {name}", full, os.path.join(d, "shapes", name + ".off"), os.path.join(d, "maps", f"{name}_smpl-base-neutro.map")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", help="substring of the pair names to run")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        j = lambda n: os.path.join(tmp, n)
        done_full = {}
        for name, full, part, gt in pairs():
            if a.only and a.only not in name:
                continue
            if full not in done_full:
                t, _ = run("fm-eigs", full, "-k", 130, "-o", j(f"f{len(done_full)}.npz"))
                done_full[full] = j(f"f{len(done_full)}.npz")
                run("fm-descriptors", done_full[full], "--subsample-step", 4, "-o", done_full[full] + ".d.npy")
            fz = done_full[full]
            t_eig, _ = run("fm-eigs", part, "-k", 130, "-o", j("p.npz"))
            mf, mp = np.load(fz)["mass"], np.load(j("p.npz"))
            ratio = mp["mass"].sum() / mf.sum()
            n2 = mp["evecs"].shape[0]
            kd = max(10, min(130, round(128 * ratio)))
            run("fm-descriptors", j("p.npz"), "--k", kd, "--subsample-step", 4, "-o", j("d2.npy"))
            common = [fz, j("p.npz"), "--descr1", fz + ".d.npy", "--descr2", j("d2.npy")]
            t_p, _ = run("fm-partial", *common, "-k", 90, "--outer", 2, "-o", j("c.npy"), "--p2p-out", j("pp.npy"))
            t_s, _ = run("fm-solve", *common, "-k", 30, "-o", j("c30.npy"))
            t_z, _ = run("fm-zoomout", fz, j("p.npz"), j("c30.npy"), "--k-final", 90, "-o", j("cz.npy"), "--p2p-out", j("pz.npy"))
            e_p = json.loads(run("fm-eval", full, j("pp.npy"), "--gt", gt)[1])["mean"]
            e_z = json.loads(run("fm-eval", full, j("pz.npy"), "--gt", gt)[1])["mean"]
            r = dict(pair=name, n_full=len(mf), n_part=n2, area_ratio=ratio, err_partial=100 * e_p, err_zoomout=100 * e_z,
                     t_partial=t_p, t_solve_zoomout=t_s + t_z, t_eigs_part=t_eig)
            rows.append(r)
            print(f"{name:32s} n2 {n2:6d} ratio {ratio:.2f}  error x100 fm-partial {r['err_partial']:6.1f}  zoomout {r['err_zoomout']:6.1f}"
                  f"  time {t_p:6.1f} s vs {t_s + t_z:5.1f} s (eigs {t_eig:5.1f} s)", flush=True)
    if rows:
        print(f"mean error x100: fm-partial {np.mean([r['err_partial'] for r in rows]):.1f}, fm-solve + fm-zoomout {np.mean([r['err_zoomout'] for r in rows]):.1f}")
    os.makedirs(os.path.join(ROOT, "out"), exist_ok=True)
    with open(os.path.join(ROOT, "out", "bench_partial.json"), "w") as f:
        json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
