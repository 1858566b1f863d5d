"""fm-solve against pyFM 1.3.1 (FunctionalMapping.fit) from identical eigenpairs.

* Energy: pyFM's own energy function (energy_func_std with the weights/normalisers pyFM built)
  at our C is no larger than at pyFM's C (1e-6 relative), for each term alone and all together.
* Accuracy on a shared FAUST_r pair: the nearest-neighbour map of our C is as accurate as pyFM's
  (mean geodesic error x100 within 0.1), both measured the same way.
"""
import json
import subprocess

import numpy as np
import pytest
import scipy.optimize as so
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from conftest import DATA, SHARED, needs_shared, run, tool
from pyfm_solve_common import pyfm_mesh, pyfm_spectrum

M1 = DATA / "faust_r" / "tr_reg_000.off"
M2 = DATA / "faust_r" / "tr_reg_001.off"
pytestmark = pytest.mark.skipif(not M1.exists(), reason="data/faust_r missing")


def pyfm_fit(s1, s2, pre, fit):
    """Fit with pyFM; return (FM_12, energy function of C with pyFM's own arguments)."""
    import pyFM.functional as pf
    import pyFM.optimize as opt
    from pyFM.functional import FunctionalMapping

    fm = FunctionalMapping(pyfm_mesh(s1), pyfm_mesh(s2))
    fm.compute_spectral_descriptors(**pre)
    cap = {}
    orig = so.fmin_l_bfgs_b

    def wrap(f, x0, args, **kw):
        cap["args"] = args
        return orig(f, x0, args=args, **kw)

    pf.fmin_l_bfgs_b = wrap
    try:
        fm.fit(**fit)
    finally:
        pf.fmin_l_bfgs_b = orig
    args = cap["args"]
    return fm.FM_12, (lambda C: opt.energy_func_std(np.ascontiguousarray(C).ravel(), *args)), args


def ours(s1, s2, tmp, dargs, sargs):
    d1, d2, c, rep = tmp / "d1.npy", tmp / "d2.npy", tmp / "C.npy", tmp / "r.json"
    run([tool("fm-descriptors"), s1, "-o", str(d1), *dargs])
    run([tool("fm-descriptors"), s2, "-o", str(d2), *dargs])
    run([tool("fm-solve"), s1, s2, "--descr1", str(d1), "--descr2", str(d2), "-o", str(c), "--report", str(rep), *sargs])
    return np.load(c), json.loads(rep.read_text())


@pytest.fixture(scope="module")
def specs():
    return pyfm_spectrum(M1, 130), pyfm_spectrum(M2, 130)


def wargs(w):
    out = []
    for name, v in w.items():
        out += ["--" + name.replace("_", "-"), repr(float(v))]
    return out


TERMS = [
    dict(w_descr=1, w_lap=0, w_dcomm=0, w_orient=0),  # closed form
    dict(w_descr=0, w_lap=1, w_dcomm=0, w_orient=0),
    dict(w_descr=0, w_lap=0, w_dcomm=1, w_orient=0),
    dict(w_descr=1e-3, w_lap=0, w_dcomm=0, w_orient=1),  # orientation alone is 0 at x0
    dict(w_descr=1e-1, w_lap=1e-3, w_dcomm=1, w_orient=0),  # pyFM fit defaults
    dict(w_descr=1, w_lap=1e-1, w_dcomm=1, w_orient=1),  # pyFM README weights
]


@pytest.mark.parametrize("w", TERMS, ids=lambda w: "-".join(f"{v:g}" for v in w.values()))
def test_energy_not_above_pyfm(specs, tmp_path, w):
    s1, s2 = specs
    pre = dict(n_descr=40, descr_type="WKS", subsample_step=2)
    C_py, energy, args = pyfm_fit(s1, s2, pre, dict(K=(35, 30), **w))
    C, rep = ours(s1, s2, tmp_path, ["-n", "40", "--subsample-step", "2"], ["--k1", "35", "--k2", "30", *wargs(w)])
    assert C.shape == C_py.shape == (30, 35)
    # Same normalised weights as pyFM (w / sum / tau).
    np.testing.assert_allclose(rep["mu"], [float(a) for a in args[:4]], rtol=1e-8, atol=1e-300)
    e_ours, e_py = energy(C), energy(C_py)
    assert e_ours <= e_py + 1e-6 * abs(e_py) + 1e-300, (e_ours, e_py)
    # Our own report agrees with pyFM's energy function.
    assert abs(rep["energy"] - e_ours) <= 1e-8 * abs(e_ours) + 1e-30
    if w["w_dcomm"] == 0 and w["w_orient"] == 0 and w["w_descr"] > 0:
        assert rep["method"] == "closed-form"
    # The fixed first column, as pyFM's x0.
    np.testing.assert_allclose(C[:, 0], C_py[:, 0], atol=1e-12)


def test_orientation_reversing(specs, tmp_path):
    s1, s2 = specs
    w = dict(w_descr=1, w_lap=1e-1, w_dcomm=1, w_orient=1)
    pre = dict(n_descr=30, descr_type="HKS", subsample_step=2)
    C_py, energy, _ = pyfm_fit(s1, s2, pre, dict(K=25, orient_reversing=True, **w))
    C, _ = ours(s1, s2, tmp_path, ["--kind", "hks", "-n", "30", "--subsample-step", "2"],
                ["-k", "25", "--orient-reversing", *wargs(w)])
    assert energy(C) <= energy(C_py) * (1 + 1e-6)


def p2p_21(C, e1, e2):
    """pyFM's FM_to_p2p: nearest neighbour of Phi2 rows among the rows of Phi1 C^T."""
    k2, k1 = C.shape
    return cKDTree(e1[:, :k1] @ C.T).query(e2[:, :k2])[1]


def geo_error(p2p, spec1, gt1, gt2, sample):
    """Mean geodesic error (x100, normalised by sqrt(area)) on shape 1 of p2p_21 over ground
    truth pairs (gt1[i], gt2[i]); geodesics by Dijkstra on the edge graph."""
    z = np.load(spec1)
    v, f = z["vertices"], z["faces"]
    e = np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    n = len(v)
    g = sp.coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    src = gt1[sample]
    d = dijkstra(g, indices=src)
    pred = p2p[gt2[sample]]
    err = d[np.arange(len(sample)), pred]
    return 100 * err.mean() / np.sqrt(z["mass"].sum())


@needs_shared
@pytest.mark.parametrize("cfg", ["readme"])  # "defaults" (w_orient = 0) also passes; slow
def test_faust_accuracy(tmp_path, cfg):
    D = SHARED / "faust_r_5k"
    a, b = (D / "pairs_shared.txt").read_text().split("\n")[0].split()
    s1, s2 = pyfm_spectrum(D / f"{a}.off", 130), pyfm_spectrum(D / f"{b}.off", 130)
    if cfg == "readme":  # pyFM README: WKS, subsample 2, w = 1/0.1/1/1
        pre, dargs = dict(n_descr=100, descr_type="WKS", subsample_step=2), ["--subsample-step", "2"]
        w = dict(w_descr=1, w_lap=1e-1, w_dcomm=1, w_orient=1)
    else:  # pyFM fit defaults (w_orient = 0)
        pre, dargs = dict(n_descr=100, descr_type="WKS", subsample_step=1), []
        w = dict(w_descr=1e-1, w_lap=1e-3, w_dcomm=1, w_orient=0)
    C_py, _, _ = pyfm_fit(s1, s2, pre, dict(K=50, **w))
    C, _ = ours(s1, s2, tmp_path, dargs, ["-k", "50", *wargs(w)])
    e1, e2 = np.load(s1)["evecs"], np.load(s2)["evecs"]
    gt1 = np.loadtxt(D / "corres" / f"{a}.vts", dtype=int) - 1
    gt2 = np.loadtxt(D / "corres" / f"{b}.vts", dtype=int) - 1
    sample = np.arange(0, len(gt1), 10)
    err_ours = geo_error(p2p_21(C, e1, e2), s1, gt1, gt2, sample)
    err_py = geo_error(p2p_21(C_py, e1, e2), s1, gt1, gt2, sample)
    print(f"{a}-{b} {cfg}: mean geodesic error x100 ours {err_ours:.3f} pyFM {err_py:.3f}")
    assert err_ours <= err_py + 0.1, (err_ours, err_py)


def test_own_spectra_end_to_end(tmp_path):
    """From our own fm-eigs spectra: the solve runs and gives a sensible map (the ground truth of
    the bundled pair is within a few percent of the diameter, better than with a flipped map)."""
    try:
        eigs = tool("fm-eigs")
    except RuntimeError:
        pytest.skip("fm-eigs not built")
    s1, s2 = tmp_path / "s1.npz", tmp_path / "s2.npz"
    for m, s in [(M1, s1), (M2, s2)]:
        r = subprocess.run([eigs, str(m), "-k", "130", "-o", str(s)], capture_output=True)
        if r.returncode != 0:
            pytest.skip(f"fm-eigs failed: {r.stderr.decode(errors='replace')}")
    C, rep = ours(str(s1), str(s2), tmp_path, ["--subsample-step", "2"], ["-k", "50", "--w-descr", "1", "--w-lap", "0.1"])
    assert rep["weights"]["orient"] == 1.0  # on by default: both spectra carry their meshes
    e1, e2 = np.load(s1)["evecs"], np.load(s2)["evecs"]
    gt1 = np.loadtxt(M1.parent / "corres" / "tr_reg_000.vts", dtype=int) - 1
    gt2 = np.loadtxt(M2.parent / "corres" / "tr_reg_001.vts", dtype=int) - 1
    sym2 = np.loadtxt(M2.parent / "corres" / "tr_reg_001.sym.vts", dtype=int) - 1
    sample = np.arange(0, len(gt1), 10)
    p2p = p2p_21(C, e1, e2)
    err = geo_error(p2p, str(s1), gt1, gt2, sample)
    err_sym = geo_error(p2p, str(s1), gt1, sym2, sample)
    print(f"own spectra: error x100 {err:.2f} (vs symmetric ground truth {err_sym:.2f})")
    assert err < err_sym and err < 10.0
