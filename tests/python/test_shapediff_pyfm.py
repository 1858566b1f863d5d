"""fm-shapediff against pyFM 1.3.1's shape differences (pyFM/spectral/shape_difference.py:
area_SD, conformal_SD, compute_SD with SD_type "spectral" and "semican"), on our spectra (fm-eigs)
and our maps (tests/golden: fm-solve's C12_50 and fm-zoomout's p2p_21 of the bundled pair), to
1e-8 relative to the largest entry. The pyFM meshes carry exactly our eigenpairs and lumped mass
(pyfm_mesh) and pyFM's own cotangent stiffness. Also times pyFM's compute_SD against the tool.

The bundled pair (data/faust_r) is part of the repository: nothing here is skipped."""
import time

import numpy as np
import pytest

from conftest import DATA, ROOT, SHARED, run, tool
from pyfm_solve_common import pyfm_mesh

M1 = DATA / "faust_r" / "tr_reg_000.off"
M2 = DATA / "faust_r" / "tr_reg_001.off"
GOLDEN = ROOT / "tests" / "golden"


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    if not M1.exists():
        raise AssertionError(f"{M1} missing: the bundled pair is part of the repository")
    d = tmp_path_factory.mktemp("shapediff")
    s1, s2 = d / "s1.npz", d / "s2.npz"
    run([tool("fm-eigs"), str(M1), "-k", "100", "-o", str(s1), "--threads", "1"])
    run([tool("fm-eigs"), str(M2), "-k", "100", "-o", str(s2), "--threads", "1"])
    from pyFM.mesh import laplacian

    meshes = []
    for s in (s1, s2):
        m = pyfm_mesh(s)
        m.stiffness = laplacian.cotangent_weights(m.vertices, m.faces)
        meshes.append(m)
    return d, s1, s2, meshes[0], meshes[1]


def ours(d, *args):
    out = d / "sd.npz"
    run([tool("fm-shapediff"), *map(str, args), "-o", str(out), "-q"])
    z = np.load(out)
    return z["area"], z["conformal"]


def close(a, b, rows=slice(None)):
    assert a.shape == b.shape, (a.shape, b.shape)
    a, b = a[rows], b[rows]
    scale = max(1.0, np.abs(b).max())
    err = np.abs(a - b).max() / scale
    assert err <= 1e-8, f"max deviation {err:.3e} (relative to {scale:.3e})"


def close_conformal(a, b):
    """D_C row by row: rows 1.. to 1e-8 of their largest entry; row 0 (pinv of lambda_0) is 0 on
    both sides when numpy's cutoff zeroes 1/lambda_0, else 1/lambda_0 times round-off of the
    products on both sides, compared to 1e-8 of its own largest entry."""
    close(a, b, slice(1, None))
    if not b[0].any():
        assert not a[0].any(), a[0]
    else:
        close(a, b, slice(0, 1))


def test_from_fmap(pair):
    from pyFM.spectral.shape_difference import area_SD, conformal_SD

    d, s1, s2, m1, m2 = pair
    c = np.load(GOLDEN / "C12_50.npy")
    a, co = ours(d, s1, s2, GOLDEN / "C12_50.npy")
    close(a, area_SD(c))
    close_conformal(co, conformal_SD(c, m1.eigenvalues, m2.eigenvalues))


@pytest.mark.parametrize("sd_type", ["spectral", "semican"])
def test_compute_sd(pair, sd_type):
    from pyFM.spectral.shape_difference import compute_SD

    d, s1, s2, m1, m2 = pair
    p2p = np.load(GOLDEN / "p2p_21.npy")
    ra, rc = compute_SD(m1, m2, k1=30, k2=90, p2p=p2p, SD_type=sd_type)
    args = [s1, s2, "--p2p", GOLDEN / "p2p_21.npy", "-k", 30, "--type", sd_type]
    if sd_type == "spectral":
        args += ["--k2", 90]
    a, co = ours(d, *args)
    close(a, ra)
    close_conformal(co, rc)


@pytest.mark.parametrize("sd_type", ["spectral", "semican"])
def test_compute_sd_defaults(pair, sd_type):
    """pyFM's defaults: k1 = all of mesh1's eigenpairs, k2 = 3 k1 cut to what mesh2 stores."""
    from pyFM.spectral.shape_difference import compute_SD

    d, s1, s2, m1, m2 = pair
    p2p = np.load(GOLDEN / "p2p_21.npy")
    ra, rc = compute_SD(m1, m2, p2p=p2p, SD_type=sd_type)
    a, co = ours(d, s1, s2, "--p2p", GOLDEN / "p2p_21.npy", "--type", sd_type)
    assert a.shape == (100, 100)
    close(a, ra)
    close_conformal(co, rc)


def test_speed_against_pyfm(pair, capsys):
    """Wall time of the tool (process start, reading two spectra, writing) against pyFM's
    compute_SD alone (meshes in memory), k1 = 50 spectral, median of 5; printed only (on the
    shared 2-core machine the whole-run time swings 2x with the load: scripts/bench_shapediff.py
    records the comparison, best of 5, pyFM pinned and unpinned)."""
    from pyFM.spectral.shape_difference import compute_SD

    d, s1, s2, m1, m2 = pair
    p2p = np.load(GOLDEN / "p2p_21.npy")
    ts_py, ts_us = [], []
    for _ in range(5):
        t = time.perf_counter()
        compute_SD(m1, m2, k1=50, p2p=p2p, SD_type="spectral")
        ts_py.append(time.perf_counter() - t)
        t = time.perf_counter()
        ours(d, s1, s2, "--p2p", GOLDEN / "p2p_21.npy", "-k", 50)
        ts_us.append(time.perf_counter() - t)
    py, us = np.median(ts_py), np.median(ts_us)
    with capsys.disabled():
        print(f"\ncompute_SD spectral k1=50: pyFM {py * 1e3:.2f} ms, fm-shapediff (whole run) {us * 1e3:.2f} ms, ratio pyFM/ours {py / us:.2f}")
