"""`make bench` as a user runs it, on a one-pair dataset built from the bundled FAUST_r pair (so it
runs anywhere): the recipe must keep every intermediate, build nothing on a second run, and time
the pair end to end by `make -j2` in a fresh tree (wall.time), whose map is evaluated too.

What can fail: the chain of pattern rules deleting its intermediates (a `.PRECIOUS` that matches
no rule did exactly that), the wall-clock run not building the map, or building another one (its
mean error must be the staged run's: the same tools on the same meshes, only the thread count of
the per-shape tools differs, which moves eigenvector entries by about 1e-11).
"""
import json
import os
import subprocess
import tempfile

import numpy as np

from conftest import ROOT

A, B = "tr_reg_000", "tr_reg_001"


# The recipe records every run in bench/results/; the test's runs go to a scratch folder instead.
RESULTS = tempfile.mkdtemp(prefix="fmtools-bench-results-")


def make(*args, **kw):
    env = dict(os.environ, BENCH_RESULTS=RESULTS)
    return subprocess.run(["make", "--no-print-directory", *args], cwd=ROOT, capture_output=True, text=True, env=env, **kw)


def test_bench_keeps_intermediates_and_times_the_pair_end_to_end(tmp_path):
    shared = tmp_path / "shared"
    ds = shared / "faust_r_5k"
    (ds / "corres").mkdir(parents=True)
    for s in (A, B):
        (ds / f"{s}.off").symlink_to(ROOT / "data" / "faust_r" / f"{s}.off")
        (ds / "corres" / f"{s}.vts").symlink_to(ROOT / "data" / "faust_r" / "corres" / f"{s}.vts")
    (ds / "pairs_shared.txt").write_text(f"{A}\t{B}\n")
    out = tmp_path / "out"
    args = [f"SHARED={shared}", "DATASET=faust_r_5k", "PAIRS=1", "PYFM=0", f"BENCH_OUT={out}"]
    r = make("bench", *args)
    assert r.returncode == 0, r.stderr

    bd = out / "faust_r_5k"
    pair = bd / "pair" / f"{A}__{B}"
    for f in [bd / "shape" / f"{s}.{x}" for s in (A, B) for x in ("L.npz", "S.npz", "wks.npy")] + \
             [pair / x for x in ("C0.npy", "C.npy", "p2p.npy", "report.json", "wall.time", "wall_report.json")]:
        assert f.exists(), f"{f.name} was not kept"
    wall_tree = pair / "wall" / "faust_r_5k"
    assert (wall_tree / "shape" / f"{A}.S.npz").exists()

    s = json.loads((bd / "summary.json").read_text())
    assert s["wall_per_pair"] > 0
    assert abs(s["wall_error"] - s["error"]) < 1e-4, (s["wall_error"], s["error"])
    staged = np.load(pair / "p2p.npy")
    wall = np.load(wall_tree / "pair" / f"{A}__{B}" / "p2p.npy")
    assert wall.shape == staged.shape == (5000,)
    assert np.mean(wall == staged) > 0.99
    assert "end to end, wall clock" in (bd / "summary.md").read_text()

    # Everything is up to date: a second run rebuilds nothing.
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    r = make("bench", *args)
    assert r.returncode == 0, r.stderr
    after = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    assert after == before, sorted(str(p.relative_to(out)) for p in after if before.get(p) != after[p])
