"""fm-pmf and fm-geodesic against ground truth and pyFM.

- fm-pmf on a shared FAUST pair (6890 vertices, identity ground truth), starting from the
  nearest-neighbour map of a pyFM WKS functional map: the output is a permutation and its mean
  geodesic error is lower than the input's.
- fm-geodesic against pyFM's pure-Python heat method (same method, same t = mean edge^2) and
  against SciPy's Dijkstra on the edge graph (an upper bound).
"""
import json
import sys
import warnings

import numpy as np
import pytest
from scipy.sparse import coo_matrix, csgraph

from conftest import DATA, ROOT, SHARED, load_off, needs_shared, run, tool, write_off

sys.path.insert(0, str(ROOT / "scripts"))
from pmf_noisy_map import noisy_map  # noqa: E402

F6890 = SHARED / "faust_6890"


def area(v, f):
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()


def geodesics(mesh, tmp, sources=None):
    out = tmp / "D.npy"
    args = [tool("fm-geodesic"), str(mesh), "-o", str(out)]
    if sources is None:
        args += ["--all", "--f32"]
    else:
        np.save(tmp / "src.npy", np.asarray(sources, dtype=np.int64))
        args += ["--sources", str(tmp / "src.npy")]
    run(args)
    return np.load(out)


@needs_shared
def test_pmf_faust_noisy_wks_map(tmp_path):
    m1, m2 = F6890 / "tr_reg_000.off", F6890 / "tr_reg_001.off"
    warnings.simplefilter("ignore", DeprecationWarning)
    p0 = noisy_map(str(m1), str(m2))
    n = p0.shape[0]
    assert n == 6890 and len(np.unique(p0)) < n  # not a bijection
    np.save(tmp_path / "p0.npy", p0)
    out, rep = tmp_path / "p.npy", tmp_path / "r.json"
    run([tool("fm-pmf"), str(m1), str(m2), str(tmp_path / "p0.npy"), "-o", str(out), "--report", str(rep)])
    p = np.load(out)
    r = json.load(open(rep))
    assert r["mode"] == "full" and r["bijective"] is True and r["input_bijective"] is False
    assert p.dtype == np.int64 and p.shape == (n,)
    assert np.array_equal(np.sort(p), np.arange(n)), "output is not a permutation"
    # Geodesic errors on mesh 1 against the identity ground truth, normalised by sqrt(area).
    D = geodesics(m1, tmp_path)  # D[i, j] = d(j -> i)
    v, f = load_off(m1)
    sa = np.sqrt(area(v, f))
    e0 = D[p0, np.arange(n)] / sa
    e1 = D[p, np.arange(n)] / sa
    print(f"mean geodesic error {e0.mean():.4f} -> {e1.mean():.4f}, median {np.median(e0):.4f} -> {np.median(e1):.4f}")
    assert e1.mean() < 0.8 * e0.mean()
    assert np.median(e1) < np.median(e0)


def edge_graph(v, f):
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    n = len(v)
    return coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()


def test_geodesic_vs_pyfm_heat_and_dijkstra(tmp_path):
    from pyFM.mesh import TriMesh
    from pyFM.mesh import geometry as geom

    mesh = DATA / "faust_r" / "tr_reg_000.off"
    v, f = load_off(mesh)
    src = [0, 1234, 4000]
    D = geodesics(mesh, tmp_path, src)
    assert D.shape == (len(v), len(src)) and D.dtype == np.float64
    # Dijkstra upper bound, with a tolerance: the heat method smooths (t = h^2) and overestimates
    # by up to ~0.8 h within ~10 edges of the source on this irregular remesh (measured).
    G = edge_graph(v, f)
    Dj = csgraph.dijkstra(G, directed=False, indices=src).T
    h = np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean()
    assert np.all(D <= 1.02 * Dj + h)
    far = Dj > 20 * h
    assert np.all(D[far] <= 1.02 * Dj[far])
    assert np.all(D[src, range(len(src))] == 0)
    # pyFM's pure-Python heat method with the same operators (its constant is fixed by the
    # minimum instead of the source, and its Poisson solve uses the singular W directly).
    warnings.simplefilter("ignore", DeprecationWarning)
    m = TriMesh.load(str(mesh))
    m.process(k=0)
    P = geom.heat_geodesic_from(np.array(src), m.vertices, m.faces, m.face_normals, m.mass, W=m.stiffness,
                                t=m._heat_time())
    P = P - P[src, range(len(src))]
    rel = np.abs(D - P).max() / Dj.max()
    print("max |fm-geodesic - pyFM heat| / diameter:", rel)
    assert rel < 1e-3


def test_pmf_matches_dense_scipy_reference(tmp_path):
    """With every neighbour and every candidate kept, fm-pmf is exactly the dense PMF:
    S = K2^T Pi K1^T (D[i, j] = d(j -> i) kernels, truncated at 3 sigma), maximised by SciPy's
    linear_sum_assignment, sigma shrinking. Same objective at every iteration, same final map."""
    import trimesh
    from scipy.optimize import linear_sum_assignment

    ico = trimesh.creation.icosphere(subdivisions=3)  # 642 vertices
    v1, f = np.asarray(ico.vertices), np.asarray(ico.faces)
    v2 = v1 * np.array([1.0, 0.8, 1.25])  # an ellipsoid: same connectivity
    m1, m2 = tmp_path / "m1.off", tmp_path / "m2.off"
    write_off(m1, v1, f)
    write_off(m2, v2, f)
    n = len(v1)
    rng = np.random.default_rng(0)
    p0 = np.arange(n)
    sel = rng.choice(n, n // 3, replace=False)
    p0[sel] = p0[rng.permutation(sel)]  # a noisy permutation
    np.save(tmp_path / "p0.npy", p0.astype(np.int64))
    out, rep = tmp_path / "p.npy", tmp_path / "r.json"
    run([tool("fm-pmf"), str(m1), str(m2), str(tmp_path / "p0.npy"), "--sigma", "0.15", "--iters", "5",
         "--neighbours", "100000", "--candidates", "100000", "-o", str(out), "--report", str(rep)])
    p, r = np.load(out), json.load(open(rep))
    run([tool("fm-geodesic"), str(m1), "--all", "-o", str(tmp_path / "D1.npy")])
    run([tool("fm-geodesic"), str(m2), "--all", "-o", str(tmp_path / "D2.npy")])
    D1, D2 = np.load(tmp_path / "D1.npy"), np.load(tmp_path / "D2.npy")
    sa1, sa2 = np.sqrt(area(v1, f)), np.sqrt(area(v2, f))
    q = p0.copy()
    for it in r["iterations"]:
        s1, s2 = it["sigma"] * sa1, it["sigma"] * sa2
        K1 = np.where(D1 <= 3 * s1, np.exp(-D1 ** 2 / (2 * s1 ** 2)), 0.0)
        K2 = np.where(D2 <= 3 * s2, np.exp(-D2 ** 2 / (2 * s2 ** 2)), 0.0)
        S = K2.T @ K1[:, q].T  # S[y, x] = sum_y' K2[y', y] K1[x, q[y']]
        rows, cols = linear_sum_assignment(S, maximize=True)
        q = cols
        obj = S[rows, cols].sum()
        print(f"sigma {it['sigma']:.4f}: objective fm-pmf {it['score']:.6f} SciPy {obj:.6f}")
        assert abs(it["score"] - obj) <= 1e-5 * obj
    assert np.array_equal(np.sort(p), np.arange(n))
    assert (p == q).mean() > 0.99
    # and the map got better: mean distance to the truth on mesh 1
    assert D1[p, np.arange(n)].mean() < 0.5 * D1[p0, np.arange(n)].mean()
