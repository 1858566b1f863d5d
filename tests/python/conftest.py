"""Shared fixtures for the Python-side tests: paths to the built tools and the data."""
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = ROOT / "target" / "release"
DATA = ROOT / "data"  # meshes bundled in the repo
SHARED = ROOT.parent / "shared" / "data"  # benchmark data beside the checkout, when present


def tool(name):
    p = BIN / name
    if not p.exists():
        raise RuntimeError(f"{p} missing: run `cargo build --release` first")
    return str(p)


def run(args, **kw):
    """Run a tool, fail the test with its stderr if it fails."""
    r = subprocess.run(args, capture_output=True, **kw)
    if r.returncode != 0:
        raise AssertionError(f"{args} failed ({r.returncode}): {r.stderr.decode(errors='replace')}")
    return r


needs_shared = pytest.mark.skipif(not SHARED.exists(), reason="../shared/data not present")


@pytest.fixture
def tmp(tmp_path):
    return tmp_path
