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


def ours(tmp, v, f, *extra, kind="robust"):
    mesh = tmp / "m.off"
    write_off(mesh, v, f)
    out = tmp / "L.npz"
    run([tool("fm-laplace"), str(mesh), "--laplacian", kind, *extra, "-o", str(out), "-q"])
    z = np.load(out)
    W = sp.csc_matrix((z["W_data"], z["W_indices"], z["W_indptr"]), shape=tuple(z["W_shape"]))
    return W, z["M"]


def compare(tmp, v, f, mollify=None, kind="robust"):
    extra = [] if mollify is None else ["--mollify", repr(mollify)]
    W, M = ours(tmp, v, f, *extra, kind=kind)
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


def with_needles(v, f):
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
    return v2


def test_needles(tmp):
    v, f = faust()
    dl, dm = compare(tmp, with_needles(v, f), f)
    assert dl < TOL and dm < TOL, (dl, dm)


def test_intrinsic_delaunay_on_a_closed_mesh(tmp):
    """--laplacian intrinsic-delaunay (no tufted cover) on a closed manifold mesh is the tufted
    Laplacian (the cover is two copies of the mesh): the package's, on FAUST with needles."""
    v, f = faust()
    dl, dm = compare(tmp, with_needles(v, f), f, kind="intrinsic-delaunay")
    assert dl < TOL and dm < TOL, (dl, dm)


def test_small_nonmanifold(tmp):
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -0.7, 0.6], [0.4, -0.5, -0.9],
                  [1.5, 1, 0.1], [0.2, 1.3, 0.8], [-0.6, 0.4, -0.2], [1.1, 1.9, 0.3]], float)
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 5, 2], [2, 5, 6], [0, 2, 7], [2, 8, 5],
                  [6, 5, 8], [2, 6, 8]])
    for mollify in (None, 0.0, 1e-3):
        dl, dm = compare(tmp, v, f, mollify)
        assert dl < TOL and dm < TOL, (mollify, dl, dm)


# ---------------------------------------------------------------------------------------------
# Point clouds: fm-laplace CLOUD.npy (the robust point cloud Laplacian) against
# robust_laplacian.point_cloud_laplacian on the same points, same n_neighbors and mollification.
#
# Entry-wise equality is out of reach, and the reason is measured here: the package's result
# depends on the order of its own triangle soup. Each surface triangle is found by up to three
# centres, and coincident copies are glued in input order by the tufted cover; the order and
# corner rotation of each patch's triangles follow the sweep direction, which follows the sign
# of Eigen's SVD normal (an arbitrary sign we cannot reproduce). Shuffling the package's own
# soup changes its L by about 4% of the largest entry and its eigenvalues by about 1e-3. So:
# (1) the tufted part is checked exactly: our L, M equal robust_laplacian.mesh_laplacian of our
#     soup (the npz's cloud_triangles) / 3 to 1e-10; (2) against point_cloud_laplacian itself,
#     the total mass to 1e-3 and eigenvalues 1..49 to SPEC_TOL relative. Measured: FAUST_r 5k
#     points 5.4e-4 (area 1.2e-5), FAUST 6890 3.2e-4, sphere 3k 3.9e-4, every other FAUST_r
#     point with 10 neighbours 3.9e-3 (area 4.3e-4), with 20 and no mollification 5.8e-3 (area
#     8e-4). Reordering the package's soup alone moves its eigenvalues by 9e-5: the rest is
#     the triangle set, which depends on the sweep direction (the 1e-4 slack accepts barely
#     non-empty circles greedily), i.e. on the normal's sign; no simple sign rule reproduces
#     Eigen's (tried: numpy's, largest component positive, z or x positive: 160-210 of 4999
#     points still differ).

from conftest import SHARED, needs_shared  # noqa: E402

SPEC_TOL = 1e-2


def ours_cloud(tmp, pts, *extra):
    cloud = tmp / "cloud.npy"
    np.save(cloud, np.ascontiguousarray(pts, dtype=np.float64))
    out = tmp / "Lc.npz"
    run([tool("fm-laplace"), str(cloud), *extra, "-o", str(out), "-q"])
    z = np.load(out)
    W = sp.csc_matrix((z["W_data"], z["W_indices"], z["W_indptr"]), shape=tuple(z["W_shape"]))
    assert z["faces"].shape == (0, 3)
    assert np.array_equal(z["vertices"], pts)
    return W, z["M"], z["cloud_triangles"]


def spectrum(W, m, k=50):
    import scipy.sparse.linalg as sla
    vals = sla.eigsh(sp.csc_matrix(W), k=k, M=sp.diags(m).tocsc(), sigma=-1e-8, which="LM")[0]
    return np.sort(vals)


def compare_cloud(tmp, pts, n_neighbors=30, mollify=1e-5):
    extra = ["--neighbors", str(n_neighbors), "--mollify", repr(mollify)]
    W, M, soup = ours_cloud(tmp, pts, *extra)
    # (1) the tufted Laplacian of our soup, by the package
    L_s, M_s = robust_laplacian.mesh_laplacian(pts, soup, mollify_factor=mollify)
    L_s = sp.csc_matrix(L_s) / 3
    m_s = M_s.diagonal() / 3
    dl = abs(W - L_s).max() / abs(L_s).max()
    dm = np.abs(M - m_s).max() / np.abs(m_s).max()
    assert dl < TOL and dm < TOL, ("tufted part", dl, dm)
    # (2) the package's point cloud Laplacian
    L_ref, M_ref = robust_laplacian.point_cloud_laplacian(pts, mollify_factor=mollify, n_neighbors=n_neighbors)
    m_ref = M_ref.diagonal()
    area = abs(M.sum() - m_ref.sum()) / m_ref.sum()
    e, e_ref = spectrum(W, M), spectrum(L_ref, m_ref)
    de = np.max(np.abs(e[1:] - e_ref[1:]) / e_ref[1:])
    print(f"n={len(pts)} k={n_neighbors} mollify={mollify}: tufted part L {dl:.1e} M {dm:.1e}; "
          f"vs point_cloud_laplacian: area {area:.1e}, eigenvalues 1..49 {de:.1e}")
    assert area < 1e-3, area
    assert abs(e[0]) < 1e-8 and abs(e_ref[0]) < 1e-8
    assert de < SPEC_TOL, de
    return de


def test_cloud_bundled_vertices(tmp):
    v, _ = faust()  # the 5k vertices of the bundled FAUST_r mesh, as a point cloud
    compare_cloud(tmp, v)


def test_cloud_other_neighbourhoods(tmp):
    v, _ = faust()
    for k, mollify in ((10, 1e-5), (20, 0.0), (45, 1e-3)):
        compare_cloud(tmp, v[::2].copy(), k, mollify)


@needs_shared
def test_cloud_faust_6890(tmp):
    v, _ = load_off(SHARED / "faust_6890" / "tr_reg_005.off")
    compare_cloud(tmp, v)


def test_cloud_sphere(tmp):
    rng = np.random.default_rng(7)
    p = rng.standard_normal((3000, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    compare_cloud(tmp, p)


def test_reference_depends_on_its_soup_order(tmp):
    """Why (2) is not entry-wise: the package itself, on one soup in two orders."""
    v, _ = faust()
    _, _, soup = ours_cloud(tmp, v)
    L1, M1 = robust_laplacian.mesh_laplacian(v, soup)
    L2, M2 = robust_laplacian.mesh_laplacian(v, soup[np.random.default_rng(0).permutation(len(soup))])
    d = abs(L1 - L2).max() / abs(L1).max()
    e1, e2 = spectrum(L1, M1.diagonal()), spectrum(L2, M2.diagonal())
    de = np.max(np.abs(e1[1:] - e2[1:]) / e1[1:])
    print(f"robust_laplacian on a reordered soup: L changes by {d:.1e} of its largest entry, eigenvalues by {de:.1e}")
    assert d > 1e-3
