"""fm-transfer against pyFM and ground truth (issue 6).

Spectra are made with pyFM (TriMesh.process, lumped mass) so these tests do not depend on our
fm-eigs. Ground-truth functional maps: C12 = Phi2^T M2 Pi21 Phi1 (pyFM's p2p_to_FM with A2) on
FAUST (identity correspondence), or the least-squares fit on the FAUST_r landmark files.
"""
import subprocess
import warnings

import numpy as np
import pytest

from conftest import DATA, SHARED, needs_shared, run, tool

warnings.filterwarnings("ignore", category=DeprecationWarning)


def make_spectrum(mesh_path, k, out):
    from pyFM.mesh import TriMesh

    m = TriMesh.load(str(mesh_path)) if hasattr(TriMesh, "load") else TriMesh(str(mesh_path))
    m.process(k=k, verbose=False)
    mass = m.mass.diagonal()
    assert m.mass.nnz == len(mass)  # lumped: the spectrum's (n,) mass is all of A
    np.savez(out, evals=m.eigenvalues, evecs=m.eigenvectors, mass=mass,
             vertices=np.asarray(m.vertices, float), faces=np.asarray(m.faces, np.int64))
    return m


def load(p):
    z = np.load(p)
    return {k: z[k] for k in z.files}


def ft(*args):
    return run([tool("fm-transfer"), *map(str, args)])


def rel_err(g, f, mass):
    """M-weighted L2 error relative to the norm of the centred f."""
    fc = f - (mass[:, None] * f).sum(0) / mass.sum()
    return np.sqrt((mass[:, None] * (g - f) ** 2).sum() / (mass[:, None] * fc ** 2).sum())


def band_labels(x):
    """A fixed partition: 5 height bands, each split left/right (10 segments)."""
    y = (x[:, 1] - x[:, 1].min()) / np.ptp(x[:, 1])
    return np.minimum((y * 5).astype(np.int64), 4) * 2 + (x[:, 0] > np.median(x[:, 0]))


# ---------------------------------------------------------------------------------------------
# FAUST 6890 (shared): identity ground truth

@pytest.fixture(scope="module")
def faust(tmp_path_factory):
    if not SHARED.exists():
        pytest.skip("../shared/data not present")
    d = tmp_path_factory.mktemp("faust")
    src = SHARED / "faust_6890"
    s1, s2 = d / "s1.npz", d / "s2.npz"
    make_spectrum(src / "tr_reg_000.off", 100, s1)
    make_spectrum(src / "tr_reg_001.off", 100, s2)
    a, b = load(s1), load(s2)
    # Identity p2p: C12 = Phi2^T M2 Phi1 (pyFM p2p_to_FM(arange(n), ..., A2=M2)), C21 alike.
    from pyFM.spectral.convert import p2p_to_FM

    ident = np.arange(a["evecs"].shape[0])
    c12 = p2p_to_FM(ident, a["evecs"], b["evecs"], A2=b["mass"])
    c21 = p2p_to_FM(ident, b["evecs"], a["evecs"], A2=a["mass"])
    np.save(d / "C12.npy", c12)
    np.save(d / "C21.npy", c21)
    np.save(d / "X1.npy", a["vertices"])
    np.save(d / "ident.npy", ident)
    return dict(d=d, s1=s1, s2=s2, a=a, b=b, c12=c12, c21=c21)


@needs_shared
def test_coordinate_transfer_error_falls_with_k(faust):
    d, a, b = faust["d"], faust["a"], faust["b"]
    x1 = a["vertices"]
    errs = []
    for k in (20, 50, 100):
        ft(faust["s1"], faust["s2"], "--fmap", d / "C12.npy", "-k", k, d / "X1.npy", "-o", d / f"X2_{k}.npy")
        g = np.load(d / f"X2_{k}.npy")
        assert g.shape == x1.shape
        # Ground truth is the identity: the transferred coordinates should be x1 itself.
        errs.append(rel_err(g, x1, b["mass"]))
    print("coordinate transfer error k=20,50,100:", errs)
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.05 and errs[0] < 0.2
    # The pointwise version with the identity map is exact.
    ft(faust["s1"], faust["s2"], "--p2p", d / "ident.npy", d / "X1.npy", "-o", d / "X2p.npy")
    assert np.array_equal(np.load(d / "X2p.npy"), x1)


@needs_shared
def test_fmap_transfer_matches_pyfm(faust):
    from pyFM.functional import FunctionalMapping
    from pyFM.mesh import TriMesh

    d, a, b = faust["d"], faust["a"], faust["b"]
    m1 = TriMesh(a["vertices"], a["faces"])
    m2 = TriMesh(b["vertices"], b["faces"])
    for m, s in ((m1, a), (m2, b)):  # install the very same spectra in pyFM's meshes
        import scipy.sparse as sp

        m.eigenvalues, m.eigenvectors = s["evals"], s["evecs"]
        m.mass = sp.diags(s["mass"])
    fm = FunctionalMapping(m1, m2)
    c = faust["c12"][:60, :40]  # rectangular k2 x k1 on purpose
    np.save(d / "C_rect.npy", c)
    fm.FM_12 = c
    rng = np.random.default_rng(0)
    f = np.c_[a["vertices"], rng.standard_normal(len(a["vertices"]))]
    np.save(d / "F1.npy", f)
    want = fm.transfer(f)
    ft(faust["s1"], faust["s2"], "--fmap", d / "C_rect.npy", d / "F1.npy", "-o", d / "F2.npy")
    got = np.load(d / "F2.npy")
    assert np.abs(got - want).max() <= 1e-10 * np.abs(want).max()
    # A 1-D function stays 1-D.
    np.save(d / "f1d.npy", f[:, 3])
    ft(faust["s1"], faust["s2"], "--fmap", d / "C_rect.npy", d / "f1d.npy", "-o", d / "f2d.npy")
    g1 = np.load(d / "f2d.npy")
    assert g1.shape == (len(b["vertices"]),)
    assert np.abs(g1 - want[:, 3]).max() <= 1e-10 * np.abs(want[:, 3]).max()


@needs_shared
def test_segmentation_transfer_recovers_95_percent_area(faust):
    d, a, b = faust["d"], faust["a"], faust["b"]
    l1 = band_labels(a["vertices"])
    assert len(np.unique(l1)) == 10
    np.savetxt(d / "L1.txt", l1, fmt="%d")
    ft(faust["s1"], faust["s2"], "--fmap", d / "C12.npy", "--labels", d / "L1.txt", "-o", d / "L2.npy",
       "--soft-out", d / "soft.npy")
    l2 = np.load(d / "L2.npy")
    assert l2.dtype == np.int64 and l2.shape == l1.shape
    area = b["mass"]
    acc = area[l2 == l1].sum() / area.sum()
    print("segmentation transfer, area recovered:", acc)
    assert acc >= 0.95
    # Soft values are the transferred indicators (pyFM-style transfer), argmax gives the labels.
    soft = np.load(d / "soft.npy")
    classes = np.unique(l1)
    ind = (l1[:, None] == classes[None, :]).astype(float)
    c = faust["c12"]
    want = b["evecs"] @ (c @ (a["evecs"].T @ (a["mass"][:, None] * ind)))
    assert soft.shape == want.shape
    assert np.abs(soft - want).max() < 1e-10
    assert np.array_equal(classes[np.argmax(soft, axis=1)], l2)
    # Through the identity point map the labels come back exactly (text output).
    ft(faust["s1"], faust["s2"], "--p2p", d / "ident.npy", "--labels", d / "L1.txt", "-o", d / "L2p.txt")
    assert np.array_equal(np.loadtxt(d / "L2p.txt", dtype=np.int64), l1)


@needs_shared
def test_compose_and_invert(faust):
    d, a, b = faust["d"], faust["a"], faust["b"]
    # Ground-truth maps between the first 30 source functions and 100 target ones:
    # C21 C12 = Phi1^T M1 Phi2 Phi2^T M2 Phi1 ~ I_30.
    c12 = faust["c12"][:, :30]
    c21 = faust["c21"][:30, :]
    np.save(d / "c12_30.npy", c12)
    np.save(d / "c21_30.npy", c21)
    ft("--compose", d / "c12_30.npy", d / "c21_30.npy", "-o", d / "I.npy")
    i30 = np.load(d / "I.npy")
    assert i30.shape == (30, 30)
    assert np.abs(i30 - c21 @ c12).max() < 1e-13
    dev = np.linalg.norm(i30 - np.eye(30)) / np.sqrt(30)
    print("||C21 C12 - I||_F/sqrt(30) =", dev)
    assert dev < 0.01
    # Invert: the ground-truth C12 is not exactly orthonormal -> least squares, reported.
    r = ft("--invert", d / "C12.npy", "-o", d / "C21_inv.npy")
    msg = r.stderr.decode()
    assert "least squares" in msg and "not orthonormal" in msg, msg
    inv = np.load(d / "C21_inv.npy")
    import scipy.linalg

    assert np.abs(inv - scipy.linalg.pinv(faust["c12"])).max() < 1e-10
    assert np.abs(inv @ faust["c12"] - np.eye(100)).max() < 1e-10
    # An orthonormal map (the polar factor of C12) is inverted by its transpose.
    u, _, vt = np.linalg.svd(faust["c12"])
    q = u @ vt
    np.save(d / "Q.npy", q)
    r = ft("--invert", d / "Q.npy", "-o", d / "Qi.npy")
    assert "C21 = C12^T" in r.stderr.decode()
    assert np.array_equal(np.load(d / "Qi.npy"), q.T)


def test_compose_p2p(tmp):
    rng = np.random.default_rng(1)
    p21 = rng.integers(0, 50, size=40)  # shape 2 (40 vertices) -> shape 1 (50)
    p32 = rng.integers(0, 40, size=30)  # shape 3 (30 vertices) -> shape 2
    np.save(tmp / "p21.npy", p21)
    np.savetxt(tmp / "p32.txt", p32, fmt="%d")
    ft("--compose-p2p", tmp / "p21.npy", tmp / "p32.txt", "-o", tmp / "p31.npy")
    p31 = np.load(tmp / "p31.npy")
    assert np.array_equal(p31, p21[p32])
    # Functions pulled back in two steps equal one step through the composition.
    f = rng.standard_normal(50)
    assert np.array_equal(f[p21][p32], f[p31])


@needs_shared
def test_colors_ply_readable(faust):
    import plyfile
    import trimesh

    d, a, b = faust["d"], faust["a"], faust["b"]
    ft(faust["s1"], faust["s2"], "--fmap", d / "C12.npy", "--colors-out", d / "t.ply",
       "--source-colors-out", d / "s.ply")
    x1 = a["vertices"]
    rgb1 = (x1 - x1.min(0)) / np.ptp(x1, axis=0)
    want_s = np.round(rgb1 * 255).astype(int)
    g = b["evecs"] @ (faust["c12"] @ (a["evecs"].T @ (a["mass"][:, None] * rgb1)))
    want_t = np.round(np.clip(g, 0, 1) * 255).astype(int)
    for path, want, verts in ((d / "s.ply", want_s, a["vertices"]), (d / "t.ply", want_t, b["vertices"])):
        p = plyfile.PlyData.read(str(path))
        v = p["vertex"]
        assert v.count == len(verts)
        assert p["face"].count == len(b["faces"])
        col = np.c_[v["red"], v["green"], v["blue"]].astype(int)
        assert np.abs(col - want).max() <= 1  # rounding at .5 boundaries only
        assert np.allclose(np.c_[v["x"], v["y"], v["z"]], verts)
        t = trimesh.load(str(path), process=False)
        assert t.vertices.shape == verts.shape
        assert np.array_equal(np.asarray(t.visual.vertex_colors)[:, :3].astype(int), col)
    # The transferred colours resemble the source's vertexwise (identity ground truth).
    assert np.abs(want_t - want_s).mean() < 10
    # Labels: palette colours, one colour per label, the same on both sides.
    l1 = band_labels(x1)
    np.save(d / "L1.npy", l1)
    ft(faust["s1"], faust["s2"], "--fmap", d / "C12.npy", "--labels", d / "L1.npy", "-o", d / "L2.npy",
       "--colors-out", d / "tl.ply", "--source-colors-out", d / "sl.ply")
    l2 = np.load(d / "L2.npy")
    cs = np.asarray(trimesh.load(str(d / "sl.ply"), process=False).visual.vertex_colors)[:, :3]
    ct = np.asarray(trimesh.load(str(d / "tl.ply"), process=False).visual.vertex_colors)[:, :3]
    lut = {}
    for lab, c in zip(l1, map(tuple, cs)):
        assert lut.setdefault(lab, c) == c
    assert len(set(lut.values())) == len(lut)
    assert all(lut[lab] == tuple(c) for lab, c in zip(l2, ct))


# ---------------------------------------------------------------------------------------------
# Bundled FAUST_r pair (runs anywhere): different connectivity, landmark correspondence.

def test_bundled_faust_r_against_pyfm(tmp):
    from pyFM.spectral.convert import p2p_to_FM

    src = DATA / "faust_r"
    if not (src / "tr_reg_000.off").exists():
        pytest.skip("bundled data/faust_r missing")
    s1, s2 = tmp / "a.npz", tmp / "b.npz"
    make_spectrum(src / "tr_reg_000.off", 40, s1)
    make_spectrum(src / "tr_reg_001.off", 40, s2)
    a, b = load(s1), load(s2)
    # .vts: 1-based template indices; vertex vts1[i] of shape 1 <-> vts2[i] of shape 2.
    v1 = np.loadtxt(src / "corres" / "tr_reg_000.vts", dtype=np.int64) - 1
    v2 = np.loadtxt(src / "corres" / "tr_reg_001.vts", dtype=np.int64) - 1
    c12 = p2p_to_FM(v1, a["evecs"][:, :30], b["evecs"][v2, :30])  # least squares on landmarks
    np.save(tmp / "C12.npy", c12)
    x1 = a["vertices"]
    np.save(tmp / "X1.npy", x1)
    ft(s1, s2, "--fmap", tmp / "C12.npy", tmp / "X1.npy", "-o", tmp / "X2.npy")
    got = np.load(tmp / "X2.npy")
    want = b["evecs"][:, :30] @ (c12 @ (a["evecs"][:, :30].T @ (a["mass"][:, None] * x1)))
    assert np.abs(got - want).max() <= 1e-10 * np.abs(want).max()
    # The transferred coordinates land near the truth at the landmark vertices.
    err = np.linalg.norm(got[v2] - x1[v1], axis=1).mean() / np.sqrt(np.ptp(x1, axis=0) @ np.ptp(x1, axis=0))
    print("FAUST_r landmark coordinate error (fraction of bbox diagonal):", err)
    assert err < 0.05
    # Labels through the same map: equal to numpy's argmax of the transferred indicators.
    l1 = band_labels(x1)
    np.save(tmp / "L1.npy", l1)
    ft(s1, s2, "--fmap", tmp / "C12.npy", "--labels", tmp / "L1.npy", "-o", tmp / "L2.npy")
    classes = np.unique(l1)
    ind = (l1[:, None] == classes[None, :]).astype(float)
    soft = b["evecs"][:, :30] @ (c12 @ (a["evecs"][:, :30].T @ (a["mass"][:, None] * ind)))
    assert np.array_equal(np.load(tmp / "L2.npy"), classes[np.argmax(soft, axis=1)])
    # Point-map mode with bare meshes as the shapes: a target-sized p2p_21 that follows the
    # landmark correspondence on the landmark vertices and sends the others to source vertex 0.
    p21 = np.zeros(len(b["vertices"]), np.int64)
    p21[v2] = v1
    np.save(tmp / "p21.npy", p21)
    ft(src / "tr_reg_000.off", src / "tr_reg_001.off", "--p2p", tmp / "p21.npy", tmp / "X1.npy",
       "-o", tmp / "X2p.npy", "--colors-out", tmp / "p.ply")
    assert np.array_equal(np.load(tmp / "X2p.npy"), x1[p21])
    import plyfile

    v = plyfile.PlyData.read(str(tmp / "p.ply"))["vertex"]
    assert v.count == len(b["vertices"])
    rgb1 = np.round((x1 - x1.min(0)) / np.ptp(x1, axis=0) * 255).astype(int)
    assert np.array_equal(np.c_[v["red"], v["green"], v["blue"]].astype(int), rgb1[p21])


def test_usage_errors(tmp):
    r = subprocess.run([tool("fm-transfer"), "--invert"], capture_output=True)
    assert r.returncode == 2
    r = subprocess.run([tool("fm-transfer"), "a.npz", "b.npz"], capture_output=True)
    assert r.returncode == 2 and b"give the map" in r.stderr


def test_with_our_fm_eigs(tmp):
    """The spectra written by our fm-eigs work as fm-transfer inputs (same .npz contract)."""
    from conftest import BIN

    src = DATA / "faust_r"
    if not (BIN / "fm-eigs").exists() or not (src / "tr_reg_000.off").exists():
        pytest.skip("fm-eigs not built or bundled data missing")
    s1, s2 = tmp / "a.npz", tmp / "b.npz"
    run([tool("fm-eigs"), "-k", "30", str(src / "tr_reg_000.off"), "-o", str(s1)])
    run([tool("fm-eigs"), "-k", "30", str(src / "tr_reg_001.off"), "-o", str(s2)])
    a, b = load(s1), load(s2)
    rng = np.random.default_rng(2)
    c = rng.standard_normal((25, 30))
    np.save(tmp / "C.npy", c)
    f = rng.standard_normal((a["evecs"].shape[0], 2))
    np.save(tmp / "F.npy", f)
    ft(s1, s2, "--fmap", tmp / "C.npy", tmp / "F.npy", "-o", tmp / "G.npy")
    want = b["evecs"][:, :25] @ (c @ (a["evecs"].T @ (a["mass"][:, None] * f)))
    assert np.abs(np.load(tmp / "G.npy") - want).max() <= 1e-10 * np.abs(want).max()
    ft(s1, s2, "--fmap", tmp / "C.npy", "--colors-out", tmp / "t.ply")
    import trimesh

    assert trimesh.load(str(tmp / "t.ply"), process=False).vertices.shape == b["vertices"].shape
