"""`make demo` end to end: the whole pipeline (fm-laplace, fm-eigs, fm-descriptors, fm-solve,
fm-zoomout with --p2p-out, fm-eval) on the bundled FAUST_r pair must reach a good map.

Threshold: pyFM with the same parameters (100 eigenpairs, 100 WKS, fit at k=50 with its default
weights plus the orientation term, ZoomOut to 100) reaches a mean geodesic error of 0.0123 on this
pair (measured by fm-eval, see docs/eval.md; ours 0.0122), and ours 0.0246 without the ZoomOut
stage (fit at k=50 only; 0.0235 for pyFM without the orientation term); a broken
stage (wrong sign convention, transposed map, bad descriptors) gives far larger errors. We require
< 0.02: between a working pipeline and one that lost its refinement.
"""
import json
import os
import subprocess

import pytest

from conftest import ROOT

THRESHOLD = 0.02


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """One run of scripts/demo.sh: (its stdout, its output folder)."""
    out = tmp_path_factory.mktemp("demo")
    r = subprocess.run(["bash", str(ROOT / "scripts" / "demo.sh")], cwd=ROOT, env=dict(os.environ, OUT=str(out)),
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r.stdout, out


def test_demo_pipeline_reaches_low_error(demo):
    stdout, out = demo
    assert "mean geodesic error x100" in stdout
    for stage in ("laplace", "eigs", "wks", "solve", "zoomout", "p2p", "eval"):
        assert stage in stdout
    res = json.loads((out / "demo.json").read_text())
    rep = json.loads((out / "report.json").read_text())
    assert rep["n_pairs"] == 5000
    assert res["mean"] < THRESHOLD, f"mean geodesic error {res['mean']:.4f} >= {THRESHOLD}"
    assert (out / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_point_map_is_fm_p2p_of_the_final_map(demo, tmp_path):
    """The demo takes p2p_21 from fm-zoomout --p2p-out: it must be exactly fm-p2p's map of the
    refined C12 (the same exact nearest neighbours, searched with ZoomOut's index)."""
    import numpy as np

    _, out = demo
    sep = tmp_path / "p2p_sep.npy"
    subprocess.run([str(ROOT / "target" / "release" / "fm-p2p"), "-q", str(out / "tr_reg_000.S.npz"), str(out / "tr_reg_001.S.npz"),
                    str(out / "C12.npy"), "-o", str(sep)], check=True)
    ours, ref = np.load(out / "p2p_21.npy"), np.load(sep)
    assert ours.shape == (5000,) and np.array_equal(ours, ref)


def test_demo_runs_fm_match_next_to_the_tools(demo):
    """The demo's fm-match rows: on the demo pair the same error as the tool-by-tool pipeline
    (its refinement may keep the same map), on tr_reg_000 <- tr_reg_013 unflipped while the plain
    preset is flipped, and the two pictures of that pair."""
    stdout, out = demo
    res = json.loads((out / "demo.json").read_text())
    m = res["match"]
    assert m["ab"]["mean"] < THRESHOLD, m
    assert m["ac"]["mean"] < 0.03 < 0.1 < m["ac-plain"]["mean"], m
    for png in ("pair_013.png", "pair_013_plain.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "fm-match" in stdout
