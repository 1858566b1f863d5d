"""fm-p2p --cpd (course 7.4) against pycpd's DeformableRegistration (an independent
implementation of non-rigid CPD, MIT) on the same point sets and parameters, and the claim of
the course's figure 7.2: from a ground-truth functional map at k = 20, CPD's point map is
better than nearest neighbours."""
import json
import subprocess

import numpy as np
import pytest

from conftest import BIN, DATA, SHARED, needs_shared, run, tool

pycpd = pytest.importorskip("pycpd")


def fake_spectrum(path, evecs):
    n, k = evecs.shape
    np.savez(path, evals=np.arange(k, dtype=float), evecs=evecs, mass=np.ones(n))


def spectrum_of(mesh, k, path):
    run([tool("fm-eigs"), "-q", str(mesh), "-k", str(k), "-o", str(path)])
    return np.load(path)


def fps(x, m):
    """Farthest-point subset of the rows of x (first = row 0)."""
    idx = [0]
    d = np.full(len(x), np.inf)
    for _ in range(m - 1):
        d = np.minimum(d, ((x - x[idx[-1]]) ** 2).sum(1))
        idx.append(int(d.argmax()))
    return np.array(idx)


@pytest.mark.parametrize("k", [3, 6, 10])
def test_cpd_matches_pycpd(tmp_path, k):
    # Two bundled FAUST_r shapes, 1000 farthest-point vertices each, in a k-dimensional
    # spectral embedding; C12 = a rotation-like perturbation of the identity.
    a = spectrum_of(DATA / "faust_r" / "tr_reg_000.off", 12, tmp_path / "a.npz")
    b = spectrum_of(DATA / "faust_r" / "tr_reg_001.off", 12, tmp_path / "b.npz")
    pa, pb = a["evecs"][:, :k], b["evecs"][:, :k]
    ia, ib = fps(a["vertices"], 1000), fps(b["vertices"], 1000)
    fake_spectrum(tmp_path / "s1.npz", pa[ia])
    fake_spectrum(tmp_path / "s2.npz", pb[ib])
    rng = np.random.default_rng(k)
    c = np.eye(k) + 0.1 * rng.standard_normal((k, k))
    np.save(tmp_path / "C.npy", c)
    iters, tol, beta, lam = 40, 1e-8, 2.0, 2.0
    run([tool("fm-p2p"), "-q", str(tmp_path / "s1.npz"), str(tmp_path / "s2.npz"), str(tmp_path / "C.npy"), "--cpd",
         "--beta", str(beta), "--lambda", str(lam), "--iters", str(iters), "--tol", str(tol),
         "-o", str(tmp_path / "p.npy"), "--report", str(tmp_path / "r.json")])
    ours = np.load(tmp_path / "p.npy")
    rep = json.load(open(tmp_path / "r.json"))

    y = pa[ia] @ c.T  # centroids: Phi1 C12^T
    x = pb[ib]  # data: Phi2
    s0 = np.sqrt(((x[None, :, :] - y[:, None, :]) ** 2).sum() / (k * len(x) * len(y)))
    assert rep["scale"] == pytest.approx(s0, rel=1e-10)
    reg = pycpd.DeformableRegistration(X=x / s0, Y=y / s0, alpha=lam, beta=beta, w=0.0, tolerance=tol, max_iterations=iters)
    ty, _ = reg.register()
    theirs = ((x[:, None, :] / s0 - ty[None, :, :]) ** 2).sum(2).argmin(1)
    agree = (ours == theirs).mean()
    assert agree >= 0.99, f"k={k}: same assignment on {100 * agree:.1f}% of points"
    assert rep["iterations"] == reg.iteration
    assert rep["sigma2"] == pytest.approx(reg.sigma2, rel=1e-6, abs=1e-12)
    # Nearest neighbours without CPD differ (the test is not vacuous).
    nn = ((x[:, None, :] - y[None, :, :]) ** 2).sum(2).argmin(1)
    assert (nn != theirs).mean() > 0.05


def test_cpd_with_identity_on_the_same_shape_stays_within_an_edge(tmp_path):
    # C = I on the same shape: nearest neighbours give the identity exactly. CPD's mixture keeps a
    # variance of the order of the vertex spacing in the 20-dimensional embedding (a fixed point
    # of the EM iteration: pycpd gives the same), so neighbours can swap: the self-map stays
    # within about one edge length of the identity.
    mesh = DATA / "faust_r" / "tr_reg_000.off"
    s = tmp_path / "s.npz"
    spectrum_of(mesh, 20, s)
    np.save(tmp_path / "I.npy", np.eye(20))
    run([tool("fm-p2p"), "-q", str(s), str(s), str(tmp_path / "I.npy"), "--cpd", "-o", str(tmp_path / "p.npy")])
    r = run([tool("fm-eval"), "-q", str(mesh), str(tmp_path / "p.npy"), "--gt", "identity"])
    rep = json.loads(r.stdout)
    assert rep["mean"] < 0.014, rep["mean"]  # below the mean edge length (1.40 x100 of sqrt(area))
    p = np.load(tmp_path / "p.npy")
    assert (p == np.arange(len(p))).mean() > 0.4


def ground_truth_c(za, zb, va, vb, k):
    """C12 (k x k) fitted to the ground-truth pairs: the least-squares solution of
    Phi2[vb, :k] C12 = Phi1[va, :k] (pulled-back basis, as p2p_to_FM on the known pairs)."""
    return np.linalg.lstsq(zb["evecs"][vb, :k], za["evecs"][va, :k], rcond=None)[0]


def mean_error(mesh1, p, vts1, vts2, tmp_path):
    r = run([tool("fm-eval"), "-q", str(mesh1), str(p), "--gt", str(vts1), str(vts2)])
    return json.loads(r.stdout)["mean"]


def cpd_vs_nn(tmp_path, root, pairs, k=20):
    wins, rows = 0, []
    for a, b in pairs:
        sa, sb = tmp_path / f"{a}.npz", tmp_path / f"{b}.npz"
        za = spectrum_of(root / f"{a}.off", k, sa) if not sa.exists() else np.load(sa)
        zb = spectrum_of(root / f"{b}.off", k, sb) if not sb.exists() else np.load(sb)
        va = np.loadtxt(root / "corres" / f"{a}.vts", dtype=int) - 1
        vb = np.loadtxt(root / "corres" / f"{b}.vts", dtype=int) - 1
        np.save(tmp_path / "C.npy", ground_truth_c(za, zb, va, vb, k))
        errs = []
        for extra in ([], ["--cpd"]):
            p = tmp_path / "p.npy"
            run([tool("fm-p2p"), "-q", str(sa), str(sb), str(tmp_path / "C.npy"), "-o", str(p)] + extra)
            errs.append(mean_error(root / f"{a}.off", p, root / "corres" / f"{a}.vts", root / "corres" / f"{b}.vts", tmp_path))
        rows.append((a, b, *errs))
        wins += errs[1] < errs[0]
    return wins, rows


def test_cpd_beats_nearest_neighbours_on_the_bundled_pair(tmp_path):
    wins, rows = cpd_vs_nn(tmp_path, DATA / "faust_r", [("tr_reg_000", "tr_reg_001")])
    assert wins == 1, rows


@needs_shared
def test_cpd_beats_nearest_neighbours_on_faust_r_and_tosca(tmp_path):
    root = SHARED / "faust_r_5k"
    pairs = [l.split() for l in open(root / "pairs_shared.txt") if l.strip()][:10]
    wins, rows = cpd_vs_nn(tmp_path, root, pairs)
    assert wins >= 8, rows
    root = SHARED / "tosca_r_5k_nonisometric"
    pairs = [l.split() for l in open(root / "pairs_shared.txt") if l.strip()][:3]
    wins, rows = cpd_vs_nn(tmp_path, root, pairs)
    assert wins == len(pairs), rows
