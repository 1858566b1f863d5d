"""Shared fixtures for the Python-side tests: paths to the built tools and the data, and a rule:
under CI (the environment variable CI set) with ../shared/data present, a skipped test fails."""
import os
import pathlib
import subprocess

import numpy as np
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


def load_off(p):
    """Vertices (n x 3 float) and faces (m x 3 int) of a triangle-only OFF file."""
    tok = open(p).read().split()
    assert tok[0] == "OFF"
    nv, nf = int(tok[1]), int(tok[2])
    v = np.array(tok[4:4 + 3 * nv], float).reshape(nv, 3)
    f = np.array(tok[4 + 3 * nv:4 + 3 * nv + 4 * nf], int).reshape(nf, 4)[:, 1:]
    return v, f


def write_off(path, v, f):
    """A triangle mesh as OFF, coordinates written exactly (shortest round-trip repr)."""
    with open(path, "w") as fh:
        fh.write(f"OFF\n{len(v)} {len(f)} 0\n")
        for p in v:
            fh.write(" ".join(repr(float(c)) for c in p[:3]) + "\n")
        for t in f:
            fh.write(f"3 {t[0]} {t[1]} {t[2]}\n")


# ---------------------------------------------------------------------------------------------
# Under CI with the shared data present, every test must run: a skip there means a test lost its
# data (a wrong path, a missing dataset) or a tool, and would otherwise pass unnoticed.

def skips_fail():
    ci = os.environ.get("CI", "").strip().lower()
    return ci not in ("", "0", "false", "no") and SHARED.exists()


def _skip_reason(longrepr):
    if isinstance(longrepr, tuple) and len(longrepr) == 3:  # (path, line, "Skipped: reason")
        path, line, msg = longrepr
        return f"{msg} [{path}:{line}]"
    return str(longrepr)


def _skip_as_failure(what, longrepr):
    return (f"{what} was SKIPPED ({_skip_reason(longrepr)}), but CI is set and {SHARED} exists: "
            "under CI with the shared data every test must run (fix its data path or what it needs)")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    rep = (yield).get_result()
    # (an expected failure is reported as a skip with `wasxfail`: that is not a skip)
    if rep.skipped and not hasattr(rep, "wasxfail") and skips_fail():
        rep.longrepr = _skip_as_failure(f"test {item.nodeid}", rep.longrepr)
        rep.outcome = "failed"


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    rep = (yield).get_result()
    if rep.skipped and skips_fail():  # a whole module skipped while it was collected
        rep.longrepr = _skip_as_failure(f"module {collector.nodeid}", rep.longrepr)
        rep.outcome = "failed"


@pytest.fixture
def tmp(tmp_path):
    return tmp_path
