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

from conftest import ROOT

THRESHOLD = 0.02


def test_demo_pipeline_reaches_low_error(tmp_path):
    env = dict(os.environ, OUT=str(tmp_path / "demo"))
    r = subprocess.run(["bash", str(ROOT / "scripts" / "demo.sh")], cwd=ROOT, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "mean geodesic error x100" in r.stdout
    for stage in ("laplace", "eigs", "wks", "solve", "zoomout", "p2p", "eval"):
        assert stage in r.stdout
    res = json.loads((tmp_path / "demo" / "demo.json").read_text())
    rep = json.loads((tmp_path / "demo" / "report.json").read_text())
    assert rep["n_pairs"] == 5000
    assert res["mean"] < THRESHOLD, f"mean geodesic error {res['mean']:.4f} >= {THRESHOLD}"
    assert (tmp_path / "demo" / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
