"""fm-laplace --laplacian robust against robust_laplacian.mesh_laplacian (PyPI; Sharp and Crane
2020, geometry-central's buildTuftedLaplacian) on the same input: a FAUST mesh, the same mesh cut
open (boundary), with fins glued on some edges (non-manifold edges), with needle triangles
(vertices pushed onto an edge of a neighbouring face) and a small hand-made non-manifold mesh.
L and M must agree to 1e-10 relative (the largest entry difference over the largest entry)."""
import numpy as np
import pytest
import scipy.sparse as sp

from conftest import DATA, load_off, run, tool, write_off

robust_laplacian = pytest.importorskip("robust_laplacian")

TOL = 1e-10


def ours(tmp, v, f, *extra):
    mesh = tmp / "m.off"
    write_off(mesh, v, f)
    out = tmp / "L.npz"
    run([tool("fm-laplace"), str(mesh), "--laplacian", "robust", *extra, "-o", str(out), "-q"])
    z = np.load(out)
    W = sp.csc_matrix((z["W_data"], z["W_indices"], z["W_indptr"]), shape=tuple(z["W_shape"]))
    return W, z["M"]


def compare(tmp, v, f, mollify=None):
    extra = [] if mollify is None else ["--mollify", repr(mollify)]
    W, M = ours(tmp, v, f, *extra)
    if mollify is None:
        L_ref, M_ref = robust_laplacian.mesh_laplacian(v, f)
    else:
        L_ref, M_ref = robust_laplacian.mesh_laplacian(v, f, mollify_factor=mollify)
    L_ref = sp.csc_matrix(L_ref)
    m_ref = M_ref.diagonal()
    dl = abs(W - L_ref).max() / abs(L_ref).max()
    dm = np.abs(M - m_ref).max() / np.abs(m_ref).max()
    return dl, dm


def faust():
    return load_off(DATA / "faust_r" / "tr_reg_000.off")


def compact(v, f):
    used = np.unique(f)
    remap = -np.ones(len(v), int)
    remap[used] = np.arange(len(used))
    return v[used], remap[f]


def test_faust(tmp):
    v, f = faust()
    dl, dm = compare(tmp, v, f)
    assert dl < TOL and dm < TOL, (dl, dm)


def test_boundary(tmp):
    v, f = faust()
    keep = (v[f][:, :, 1] < np.median(v[:, 1])).all(axis=1)  # the lower half: open along a cut
    v2, f2 = compact(v, f[keep])
    dl, dm = compare(tmp, v2, f2)
    assert dl < TOL and dm < TOL, (dl, dm)


def test_nonmanifold_fins(tmp):
    v, f = faust()
    rng = np.random.default_rng(1)
    extra_v, extra_f = [], []
    for fi in rng.choice(len(f), 200, replace=False):
        a, b, c = f[fi]
        n = np.cross(v[b] - v[a], v[c] - v[a])
        n /= np.linalg.norm(n)
        extra_v.append(0.5 * (v[a] + v[b]) + 0.01 * n + 0.003 * rng.standard_normal(3))
        extra_f.append([a, b, len(v) + len(extra_v) - 1])  # a third face on the edge a-b
    v2 = np.vstack([v, np.array(extra_v)])
    f2 = np.vstack([f, np.array(extra_f)])
    dl, dm = compare(tmp, v2, f2)
    assert dl < TOL and dm < TOL, (dl, dm)


def test_needles(tmp):
    v, f = faust()
    v2 = v.copy()
    rng = np.random.default_rng(2)
    moved = set()
    for fi in rng.choice(len(f), 600, replace=False):
        a, b, c = f[fi]
        if moved & {a, b, c}:
            continue
        t = rng.uniform(0.2, 0.8)
        v2[c] = (1 - t) * v[a] + t * v[b]  # c onto the edge a-b: needles and flat triangles
        moved.add(c)
    dl, dm = compare(tmp, v2, f)
    assert dl < TOL and dm < TOL, (dl, dm)


def test_small_nonmanifold(tmp):
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -0.7, 0.6], [0.4, -0.5, -0.9],
                  [1.5, 1, 0.1], [0.2, 1.3, 0.8], [-0.6, 0.4, -0.2], [1.1, 1.9, 0.3]], float)
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 5, 2], [2, 5, 6], [0, 2, 7], [2, 8, 5],
                  [6, 5, 8], [2, 6, 8]])
    for mollify in (None, 0.0, 1e-3):
        dl, dm = compare(tmp, v, f, mollify)
        assert dl < TOL and dm < TOL, (mollify, dl, dm)
