#!/usr/bin/env python3
"""Summary of `make bench` for one dataset: mean geodesic error and per-stage time, fmtools vs
pyFM, as markdown (summary.md) and JSON (summary.json) in the dataset's bench folder, plus the
mean cumulative curves (curves.png, drawn by fm-eval --plot). Also rewrites out/bench/summary.md,
the table over every dataset benchmarked so far.

Per-pair stage times: the per-shape stages (laplace, eigs, wks) count both shapes of the pair
(as pyFM computes them per pair), even when a shape's files are shared by several pairs.
pyFM: each stage's time is the faster of the BLAS-pinned (OPENBLAS_NUM_THREADS=1
OMP_NUM_THREADS=1) and unpinned runs; its map is the unpinned run's. Both maps are evaluated by
fm-eval on the same ground truth.

End to end by the wall clock (when the bench ran with WALL=1): each pair's whole pipeline from the
raw meshes in a fresh folder by `make -j2` (its two shapes' per-shape chains side by side, one
thread each, then fm-solve | fm-zoomout as a pipe), pair/A__B/wall.time; its map is evaluated too (wall_report.json). Its ratio is taken
against pyFM's total as above (the sum of its faster stages, imports excluded), which is no more
than pyFM's own wall clock.

Usage: bench_summary.py BENCHDIR --dataset NAME --bin target/release --pairs A__B ...
"""
import argparse
import json
import pathlib
import subprocess
import sys

from bench_results import write_result

STAGES = ["laplace", "eigs", "wks", "solve", "zoomout", "p2p"]
SHAPE_STAGE_FILE = {"laplace": "L.npz", "eigs": "S.npz", "wks": "wks.npy"}


def read_time(p):
    try:
        return float(pathlib.Path(p).read_text().strip())
    except (OSError, ValueError):
        return None


def ours_times(bd, pair):
    a, b = pair.split("__")
    t = {}
    for s in STAGES:
        if s in SHAPE_STAGE_FILE:
            v = [read_time(bd / "shape" / f"{x}.{SHAPE_STAGE_FILE[s]}.time") for x in (a, b)]
            t[s] = None if None in v else sum(v)
        else:
            t[s] = read_time(bd / "pair" / pair / f"{s}.time")
    t["eval"] = read_time(bd / "pair" / pair / "eval.time")
    return t


def pyfm_times(bd, pair):
    runs = []
    for mode in ("pinned", "unpinned"):
        p = bd / "pair" / pair / f"pyfm_{mode}.json"
        if p.exists():
            runs.append(json.loads(p.read_text())["times"])
    if not runs:
        return None
    return {s: min(r[s] for r in runs) for s in STAGES}


def wall_error(bd, pair):
    p = bd / "pair" / pair / "wall_report.json"
    return json.loads(p.read_text())["mean"] if p.exists() else None


def mean(xs):
    xs = [x for x in xs if x is not None]
    return sum(xs) / len(xs) if xs else None


def fmt(x, nd=3):
    return "—" if x is None else f"{x:.{nd}f}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("benchdir")
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--bin", default="target/release")
    ap.add_argument("--pairs", nargs="+", required=True)
    ap.add_argument("--params", default="100 eigenpairs, 100 WKS, solve k=50, ZoomOut to 100")
    a = ap.parse_args()
    bd = pathlib.Path(a.benchdir)

    rows = []
    for pair in a.pairs:
        rep = json.loads((bd / "pair" / pair / "report.json").read_text())
        prep_p = bd / "pair" / pair / "pyfm_report.json"
        prep = json.loads(prep_p.read_text()) if prep_p.exists() else None
        rows.append({
            "pair": pair,
            "shape1": pair.split("__")[0],
            "shape2": pair.split("__")[1],
            "n_gt_pairs": rep["n_pairs"],
            "error": rep["mean"],
            "median": rep["median"],
            "curve": rep["curve"],
            "thresholds": rep["thresholds"],
            "times": ours_times(bd, pair),
            "pyfm_error": prep["mean"] if prep else None,
            "pyfm_curve": prep["curve"] if prep else None,
            "pyfm_times": pyfm_times(bd, pair),
            "wall": read_time(bd / "pair" / pair / "wall.time"),
            "wall_error": wall_error(bd, pair),
        })
    have_pyfm = all(r["pyfm_error"] is not None and r["pyfm_times"] for r in rows)
    have_wall = all(r["wall"] is not None for r in rows)

    n = len(rows)
    st_ours = {s: mean([r["times"][s] for r in rows]) for s in STAGES + ["eval"]}
    st_ours["total"] = sum(st_ours[s] or 0.0 for s in STAGES)
    summary = {
        "dataset": a.dataset,
        "n_pairs": n,
        "params": a.params,
        "error": mean([r["error"] for r in rows]),
        "median": mean([r["median"] for r in rows]),
        "time_per_pair": st_ours,
        "pairs": [{k: v for k, v in r.items() if "curve" not in k and k != "thresholds"} for r in rows],
    }
    if have_pyfm:
        st_py = {s: mean([r["pyfm_times"][s] for r in rows]) for s in STAGES}
        st_py["total"] = sum(st_py.values())
        summary["pyfm_error"] = mean([r["pyfm_error"] for r in rows])
        summary["pyfm_time_per_pair"] = st_py
        summary["speedup"] = {s: (st_py[s] / st_ours[s] if st_ours[s] else None) for s in STAGES + ["total"]}
    if have_wall:
        summary["wall_per_pair"] = mean([r["wall"] for r in rows])
        summary["wall_error"] = mean([r["wall_error"] for r in rows])
        if have_pyfm:
            summary["speedup_wall"] = summary["pyfm_time_per_pair"]["total"] / summary["wall_per_pair"]

    # Mean curves -> aggregated reports -> one plot.
    thr = rows[0]["thresholds"]
    agg = [("fmtools", "curve", "error")] + ([("pyFM", "pyfm_curve", "pyfm_error")] if have_pyfm else [])
    agg_files = []
    for label, ck, ek in agg:
        curve = [sum(r[ck][i] for r in rows) / n for i in range(len(thr))]
        p = bd / f"agg_{label}.json"
        p.write_text(json.dumps({"label": f"{label} {a.dataset}", "thresholds": thr, "curve": curve, "mean": summary[ek]}))
        agg_files.append(str(p))
    png = bd / "curves.png"
    r = subprocess.run([f"{a.bin}/fm-eval", "--plot", str(png), "--title", f"{a.dataset}: {n} pairs", *agg_files])
    if r.returncode != 0:
        print("bench_summary.py: plotting failed", file=sys.stderr)

    md = [f"### {a.dataset}: {n} pairs ({a.params})", ""]
    if have_pyfm:
        md += [
            f"Mean geodesic error (x100): **fmtools {100 * summary['error']:.3f}**, pyFM {100 * summary['pyfm_error']:.3f}.",
            "",
            "| stage (s per pair) | fmtools | pyFM | pyFM / fmtools |",
            "|---|---:|---:|---:|",
        ]
        for s in STAGES + ["total"]:
            md.append(f"| {s} | {fmt(st_ours[s])} | {fmt(st_py[s])} | {fmt(summary['speedup'][s], 1)}x |")
        if have_wall:
            md.append(f"| end to end, wall clock (`make -j2`) | {fmt(summary['wall_per_pair'])} | {fmt(st_py['total'])} | "
                      f"{fmt(summary['speedup_wall'], 1)}x |")
        md.append(f"| eval (fm-eval, both) | {fmt(st_ours['eval'])} | | |")
    else:
        md += [f"Mean geodesic error (x100): **fmtools {100 * summary['error']:.3f}**.", "",
               "| stage (s per pair) | fmtools |", "|---|---:|"]
        for s in STAGES + ["total", "eval"]:
            md.append(f"| {s} | {fmt(st_ours[s])} |")
        if have_wall:
            md.append(f"| end to end, wall clock (`make -j2`) | {fmt(summary['wall_per_pair'])} |")
    if st_ours["p2p"] is None:
        md += ["", "fmtools' p2p comes out of fm-zoomout (`--p2p-out`): its time is in the zoomout row."]
    if have_wall:
        md += ["", "Total: the sum of the stages, one after the other. Wall clock: the pair's whole pipeline from the "
               "raw meshes in a fresh folder, by `make -j2` over the same rules (the two shapes' laplace, eigs and wks "
               f"side by side, one thread each, then fm-solve | fm-zoomout as a pipe); its maps' mean error x100: {fmt(100 * summary['wall_error'])}."]
    md += ["", "| pair (shape 1 <- shape 2) | gt pairs | fmtools error x100 | pyFM error x100 | fmtools s | fmtools wall s | pyFM s |",
           "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        tot = sum(r["times"][s] or 0.0 for s in STAGES)
        ptot = sum(r["pyfm_times"].values()) if r["pyfm_times"] else None
        pe = None if r["pyfm_error"] is None else 100 * r["pyfm_error"]
        md.append(f"| {r['shape1']} <- {r['shape2']} | {r['n_gt_pairs']} | {100 * r['error']:.3f} | {fmt(pe)} | {tot:.2f} | "
                  f"{fmt(r['wall'], 2)} | {fmt(ptot, 2)} |")
    md += ["", f"Curves: `{png}`.", ""]
    (bd / "summary.md").write_text("\n".join(md))
    (bd / "summary.json").write_text(json.dumps(summary, indent=1))
    write_result(f"bench-{a.dataset}", summary, markdown="\n".join(md))

    # The table over all datasets benchmarked so far.
    top = bd.parent
    lines = ["| dataset | pairs | fmtools error x100 | pyFM error x100 | fmtools s/pair | pyFM s/pair | speed-up | "
             "fmtools wall s/pair (`make -j2`) | speed-up (wall) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for sj in sorted(top.glob("*/summary.json")):
        s = json.loads(sj.read_text())
        pe = s.get("pyfm_error")
        pt = s.get("pyfm_time_per_pair", {}).get("total")
        sp = s.get("speedup", {}).get("total")
        lines.append(f"| {s['dataset']} | {s['n_pairs']} | {100 * s['error']:.3f} | {fmt(None if pe is None else 100 * pe)} | "
                     f"{s['time_per_pair']['total']:.2f} | {fmt(pt, 2)} | {fmt(sp, 1)}{'x' if sp else ''} | "
                     f"{fmt(s.get('wall_per_pair'), 2)} | {fmt(s.get('speedup_wall'), 1)}{'x' if s.get('speedup_wall') else ''} |")
    (top / "summary.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
