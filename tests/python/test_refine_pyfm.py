"""fm-p2p, fm-icp and fm-zoomout against pyFM 1.3.1 (FM_to_p2p, p2p_to_FM, icp_refine,
zoomout_refine) on shared FAUST data, starting from identical eigenpairs (computed once by pyFM
and stored in the fm-eigs .npz layout) and an identical initial functional map (pyFM's own
FunctionalMapping fit with WKS descriptors)."""
import pathlib
import subprocess

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from conftest import SHARED, needs_shared, run, tool
from pyfm_solve_common import pyfm_mesh, pyfm_spectrum

FR = SHARED / "faust_r_5k"
F6 = SHARED / "faust_6890"
PAIRS = [("tr_reg_000", "tr_reg_001"), ("tr_reg_002", "tr_reg_007")]


# ---------------------------------------------------------------- helpers


def edge_graph(vertices, faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    w = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    n = len(vertices)
    g = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return g.maximum(g.T)


def sqrt_area(vertices, faces):
    v = vertices[faces]
    return np.sqrt(0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1).sum())


def geodesic_error(spec1, p2p_21, x2, x1):
    """Mean of d_1(p2p_21[x2], x1) / sqrt(area_1) over ground-truth pairs (x2 on shape 2, x1 on
    shape 1); Dijkstra on the edge graph of shape 1 from the true vertices (Kim et al. 2011)."""
    z = np.load(spec1)
    v, f = z["vertices"], z["faces"]
    src, inv = np.unique(x1, return_inverse=True)
    d = dijkstra(edge_graph(v, f), indices=src)
    return d[inv, p2p_21[x2]].mean() / sqrt_area(v, f)


def faust_r_gt(a, b, n_sample=1000):
    """Ground-truth pairs (x2 on b, x1 on a) from the .vts files (1-based), subsampled."""
    va = np.loadtxt(FR / "corres" / f"{a}.vts", dtype=np.int64) - 1
    vb = np.loadtxt(FR / "corres" / f"{b}.vts", dtype=np.int64) - 1
    sel = np.linspace(0, len(va) - 1, n_sample).astype(int)
    return vb[sel], va[sel]


def cli(name, *args):
    return run([tool(name), *map(str, args)])


# ---------------------------------------------------------------- session fixtures


@pytest.fixture(scope="session")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("refine")


@pytest.fixture(scope="session")
def faust_r(work):
    """Per pair: spectra (k=100), pyFM meshes and pyFM's initial C (20x20, WKS fit)."""
    if not SHARED.exists():
        pytest.skip("../shared/data not present")
    from pyFM.functional import FunctionalMapping

    out = {}
    for a, b in PAIRS:
        s1, s2 = pyfm_spectrum(FR / f"{a}.off", 100), pyfm_spectrum(FR / f"{b}.off", 100)
        m1, m2 = pyfm_mesh(s1), pyfm_mesh(s2)
        fm = FunctionalMapping(m1, m2)
        fm.preprocess(n_descr=100, descr_type="WKS", k_process=100, k_descr=100, subsample_step=5)
        fm.fit(K=(20, 20), w_descr=1e0, w_lap=1e-2, w_dcomm=1e-1, w_orient=0)
        c = work / f"C_{a}_{b}.npy"
        np.save(c, fm.FM_12)
        out[(a, b)] = dict(s1=s1, s2=s2, m1=m1, m2=m2, C=fm.FM_12, C_path=c)
    return out


@pytest.fixture(scope="session")
def faust6890(work):
    if not SHARED.exists():
        pytest.skip("../shared/data not present")
    # pyfm_spectrum names its cache files by the mesh stem: link the meshes under distinct names
    # so they cannot collide with the FAUST_r shapes of the same name.
    out = []
    for name in ["tr_reg_000", "tr_reg_001"]:
        link = work / f"f6890_{name}.off"
        if not link.exists():
            link.symlink_to(F6 / f"{name}.off")
        out.append(pyfm_spectrum(link, 100))
    return tuple(out)


# ---------------------------------------------------------------- conversions


@needs_shared
@pytest.mark.parametrize("adjoint", [False, True])
def test_fmap_to_p2p_matches_pyfm(faust_r, work, adjoint):
    import pyFM.spectral as spec

    d = faust_r[PAIRS[0]]
    out = work / f"p2p_adj{int(adjoint)}.npy"
    cli("fm-p2p", d["s1"], d["s2"], d["C_path"], "-o", out, *(["--adjoint"] if adjoint else []))
    ours = np.load(out)
    assert ours.dtype == np.int64 and ours.shape == (d["m2"].n_vertices,)
    ref = spec.mesh_FM_to_p2p(d["C"], d["m1"], d["m2"], use_adj=adjoint)
    assert (ours == ref).mean() >= 0.999


@needs_shared
def test_p2p_to_fmap_matches_pyfm(faust_r, work):
    import pyFM.spectral as spec

    d = faust_r[PAIRS[0]]
    n2 = d["m2"].n_vertices
    p = (np.arange(n2) * 7919) % d["m1"].n_vertices
    np.save(work / "p.npy", p)
    for k1, k2 in [(30, 30), (20, 35)]:
        out = work / f"C_{k1}_{k2}.npy"
        cli("fm-p2p", "--to-fmap", d["s1"], d["s2"], work / "p.npy", "--k1", k1, "--k2", k2, "-o", out)
        ref = spec.mesh_p2p_to_FM(p, d["m1"], d["m2"], dims=(k1, k2))
        ours = np.load(out)
        assert ours.shape == (k2, k1)
        np.testing.assert_allclose(ours, ref, atol=1e-12, rtol=0)


@needs_shared
def test_roundtrip_identity_error_falls_with_k(faust6890, work):
    """FAUST 6890 (identity ground truth): p2p -> C (k x k) -> p2p recovers the map, better as k
    grows (course figure 2.4); each step equals pyFM's conversion."""
    import pyFM.spectral as spec

    s1, s2 = faust6890
    m1, m2 = pyfm_mesh(s1), pyfm_mesh(s2)
    n = 6890
    ident = np.arange(n)
    np.save(work / "id.npy", ident)
    sample = np.arange(0, n, 7)
    errs = []
    for k in [10, 30, 60, 100]:
        c = work / f"C_id_{k}.npy"
        cli("fm-p2p", "--to-fmap", s1, s2, work / "id.npy", "--k1", k, "--k2", k, "-o", c)
        np.testing.assert_allclose(np.load(c), spec.mesh_p2p_to_FM(ident, m1, m2, dims=k), atol=1e-12, rtol=0)
        p = work / f"p_id_{k}.npy"
        cli("fm-p2p", s1, s2, c, "-o", p)
        ours = np.load(p)
        ref = spec.mesh_FM_to_p2p(np.load(c), m1, m2)
        assert (ours == ref).mean() >= 0.999
        errs.append(geodesic_error(s1, ours, sample, sample))
    assert all(a > b for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 0.5 * errs[0], errs


# ---------------------------------------------------------------- refinement


@needs_shared
@pytest.mark.parametrize("pair", PAIRS)
def test_zoomout_matches_pyfm(faust_r, work, pair):
    import pyFM.refine as ref

    d = faust_r[pair]
    k_final = 100 if pair == PAIRS[0] else 60
    c_out, p_out = work / f"zo_C_{pair[0]}.npy", work / f"zo_p_{pair[0]}.npy"
    cli("fm-zoomout", d["s1"], d["s2"], d["C_path"], "--k-final", k_final, "-o", c_out, "--p2p-out", p_out)
    c_ref, p_ref = ref.mesh_zoomout_refine(d["C"], d["m1"], d["m2"], k_final - 20, step=1, return_p2p=True)
    ours = np.load(p_out)
    assert np.load(c_out).shape == (k_final, k_final)
    assert (ours == p_ref).mean() >= 0.99
    x2, x1 = faust_r_gt(*pair)
    e_ours, e_ref = geodesic_error(d["s1"], ours, x2, x1), geodesic_error(d["s1"], p_ref, x2, x1)
    e_init = geodesic_error(d["s1"], np.load(_p2p_of(d, work)), x2, x1)
    assert abs(100 * e_ours - 100 * e_ref) <= 0.1, (e_ours, e_ref)
    assert e_ours < e_init  # ZoomOut improves the initial map


def _p2p_of(d, work):
    out = work / f"p_init_{pathlib.Path(d['C_path']).stem}.npy"
    if not out.exists():
        cli("fm-p2p", d["s1"], d["s2"], d["C_path"], "-o", out)
    return out


@needs_shared
@pytest.mark.parametrize("pair", PAIRS)
@pytest.mark.parametrize("adjoint", [False, True])
def test_icp_matches_pyfm(faust_r, work, pair, adjoint):
    import pyFM.refine as ref

    d = faust_r[pair]
    c_out, p_out = work / f"icp_C_{pair[0]}_{adjoint}.npy", work / f"icp_p_{pair[0]}_{adjoint}.npy"
    cli("fm-icp", d["s1"], d["s2"], d["C_path"], "-o", c_out, "--p2p-out", p_out, *(["--adjoint"] if adjoint else []))
    c_ref, p_ref = ref.mesh_icp_refine(d["C"], d["m1"], d["m2"], nit=10, use_adj=adjoint, return_p2p=True)
    ours, c = np.load(p_out), np.load(c_out)
    np.testing.assert_allclose(c.T @ c, np.eye(20), atol=1e-10)  # orthogonal
    assert (ours == p_ref).mean() >= 0.99
    x2, x1 = faust_r_gt(*pair)
    e_ours, e_ref = geodesic_error(d["s1"], ours, x2, x1), geodesic_error(d["s1"], p_ref, x2, x1)
    assert abs(100 * e_ours - 100 * e_ref) <= 0.1, (e_ours, e_ref)


@needs_shared
def test_icp_tolerance_mode_matches_pyfm(faust_r, work):
    import pyFM.refine as ref

    d = faust_r[PAIRS[0]]
    out = work / "icp_tol.npy"
    cli("fm-icp", d["s1"], d["s2"], d["C_path"], "--iters", 0, "--tol", 1e-6, "-o", out)
    c_ref = ref.mesh_icp_refine(d["C"], d["m1"], d["m2"], nit=0, tol=1e-6)
    np.testing.assert_allclose(np.load(out), c_ref, atol=1e-8)


@needs_shared
def test_zoomout_pipe_from_stdin(faust_r, work):
    """`... | fm-zoomout S1 S2 -` reads C from stdin; --step 5 lands on K exactly."""
    d = faust_r[PAIRS[0]]
    c = d["C_path"].read_bytes()
    r = subprocess.run([tool("fm-zoomout"), d["s1"], d["s2"], "-", "--k-final", "50", "--step", "5"], input=c, capture_output=True)
    assert r.returncode == 0, r.stderr
    out = work / "zo_pipe.npy"
    out.write_bytes(r.stdout)
    import pyFM.refine as ref

    c_ref = ref.mesh_zoomout_refine(d["C"], d["m1"], d["m2"], 6, step=5)
    assert np.load(out).shape == (50, 50)
    assert np.abs(np.load(out) - c_ref).max() < 1e-2


# ---------------------------------------------------------------- bijective


def test_bijective_is_optimal_vs_scipy(work):
    """--bijective on a small pair: a permutation whose cost equals scipy's optimal assignment."""
    import trimesh
    from scipy.optimize import linear_sum_assignment

    rng = np.random.default_rng(0)
    paths = []
    for i in range(2):
        m = trimesh.creation.icosphere(subdivisions=3)
        v = m.vertices * (1 + 0.05 * rng.standard_normal((len(m.vertices), 1)))
        p = work / f"sphere{i}.off"
        trimesh.Trimesh(v, m.faces, process=False).export(p)
        paths.append(pyfm_spectrum(p, 12))
    s1, s2 = paths
    c = np.eye(12) + 0.05 * rng.standard_normal((12, 12))
    np.save(work / "Cb.npy", c)
    cli("fm-p2p", s1, s2, work / "Cb.npy", "--bijective", "-o", work / "pb.npy")
    p = np.load(work / "pb.npy")
    assert np.array_equal(np.sort(p), np.arange(len(p)))
    z1, z2 = np.load(s1), np.load(s2)
    emb1, emb2 = z1["evecs"][:, :12] @ c.T, z2["evecs"][:, :12]
    cost = ((emb2[:, None, :] - emb1[None, :, :]) ** 2).sum(-1)
    r, col = linear_sum_assignment(cost)
    best = cost[r, col].sum()
    assert cost[np.arange(len(p)), p].sum() <= best * (1 + 1e-12) + 1e-12


# ---------------------------------------------------------------- end to end with our spectra


@needs_shared
def test_end_to_end_from_fm_eigs(work):
    """fm-eigs -> fm-p2p --to-fmap (ground truth at k=10, plus noise) -> fm-zoomout to 50, compared
    with pyFM's zoomout_refine on the same (our) eigenpairs and the same initial C."""
    import pyFM.refine as ref

    specs = []
    for name in ["tr_reg_000", "tr_reg_001"]:
        out = work / f"own_{name}.npz"
        cli("fm-eigs", F6 / f"{name}.off", "--k", 50, "-o", out)
        specs.append(out)
    s1, s2 = specs
    n = 6890
    np.save(work / "own_id.npy", np.arange(n))
    cli("fm-p2p", "--to-fmap", s1, s2, work / "own_id.npy", "--k1", 10, "--k2", 10, "-o", work / "own_C10.npy")
    c0 = np.load(work / "own_C10.npy") + 0.1 * np.random.default_rng(1).standard_normal((10, 10))
    np.save(work / "own_C0.npy", c0)
    cli("fm-p2p", s1, s2, work / "own_C0.npy", "-o", work / "own_p0.npy")
    cli("fm-zoomout", s1, s2, work / "own_C0.npy", "--k-final", 50, "-o", work / "own_Cz.npy", "--p2p-out", work / "own_pz.npy")
    _, p_ref = ref.mesh_zoomout_refine(c0, pyfm_mesh(s1), pyfm_mesh(s2), 40, step=1, return_p2p=True)
    ours = np.load(work / "own_pz.npy")
    assert (ours == p_ref).mean() >= 0.99
    sample = np.arange(0, n, 7)
    e0 = geodesic_error(s1, np.load(work / "own_p0.npy"), sample, sample)
    ez, er = geodesic_error(s1, ours, sample, sample), geodesic_error(s1, p_ref, sample, sample)
    assert abs(100 * ez - 100 * er) <= 0.1 and ez < e0, (e0, ez, er)
