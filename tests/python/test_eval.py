"""fm-eval against independent computations on the bundled FAUST_r pair.

A pyFM map (small k, so the errors range from small to large) is evaluated by fm-eval on a
subset of the .vts ground-truth pairs and, independently, in Python from the same pairs with
potpourri3d's heat method and fast marching and SciPy's Dijkstra on the edge graph.
"""
import json
import warnings

import numpy as np
import pytest
from scipy.sparse import coo_matrix, csgraph

from conftest import DATA, load_off, run, tool

FR = DATA / "faust_r"
A, B = "tr_reg_000", "tr_reg_001"


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    d = tmp_path_factory.mktemp("eval")
    from pyFM.functional import FunctionalMapping
    from pyFM.mesh import TriMesh

    warnings.simplefilter("ignore", DeprecationWarning)
    m1, m2 = TriMesh.load(str(FR / f"{A}.off")), TriMesh.load(str(FR / f"{B}.off"))
    model = FunctionalMapping(m1, m2)
    model.preprocess(n_descr=40, descr_type="WKS", k_process=30, k_descr=30)
    model.fit(K=(20, 20))
    p2p = np.asarray(model.get_p2p(), dtype=np.int64)  # p2p_21: vertex of B -> vertex of A
    np.save(d / "p2p.npy", p2p)
    va = np.loadtxt(FR / "corres" / f"{A}.vts", dtype=int)
    vb = np.loadtxt(FR / "corres" / f"{B}.vts", dtype=int)
    sel = np.arange(0, len(va), 10)
    np.savetxt(d / "a.vts", va[sel], fmt="%d")
    np.savetxt(d / "b.vts", vb[sel], fmt="%d")
    r = run([tool("fm-eval"), str(FR / f"{A}.off"), str(d / "p2p.npy"), "--gt", str(d / "a.vts"), str(d / "b.vts"),
             "--per-vertex", str(d / "e.npy")])
    rep = json.loads(r.stdout)
    V, F = load_off(FR / f"{A}.off")
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()
    # Ground-truth pairs: x1 = A.vts - 1 on shape 1, x2 = B.vts - 1 on shape 2; error on shape 1.
    x1, x2 = va[sel] - 1, vb[sel] - 1
    return dict(rep=rep, e=np.load(d / "e.npy"), V=V, F=F, sqrt_area=np.sqrt(area), x1=x1, pred=p2p[x2])


def test_report_fields(case):
    rep = case["rep"]
    assert rep["n_pairs"] == len(case["x1"]) == len(case["e"])
    assert abs(rep["sqrt_area"] - case["sqrt_area"]) < 1e-9 * case["sqrt_area"]
    assert abs(rep["mean"] - case["e"].mean()) < 1e-12
    assert abs(rep["median"] - np.median(case["e"])) < 1e-12
    t = np.array(rep["thresholds"])
    assert t[0] == 0 and abs(t[-1] - 0.25) < 1e-15 and len(t) == 101
    want = [(case["e"] <= x).mean() for x in t]
    assert np.allclose(rep["curve"], want)
    # The map is neither exact nor random: errors spread over [0, 0.25].
    assert 0.02 < rep["mean"] < 0.3


def test_matches_potpourri3d_heat_method(case):
    import potpourri3d as pp3d

    s = pp3d.MeshHeatMethodDistanceSolver(case["V"], case["F"])
    ref = np.array([s.compute_distance(int(a))[b] for a, b in zip(case["x1"], case["pred"])]) / case["sqrt_area"]
    ref = np.maximum(ref, 0)
    assert abs(case["rep"]["mean"] - ref.mean()) < 0.02 * ref.mean()
    # per pair too, for the pairs that are not tiny (the heat method's constant shift matters there)
    big = ref > 0.02
    assert np.median(np.abs(case["e"][big] - ref[big]) / ref[big]) < 0.02


def test_matches_fast_marching_and_bounded_by_dijkstra(case):
    import potpourri3d as pp3d

    V, F = case["V"], case["F"]
    fmm = pp3d.MeshFastMarchingDistanceSolver(V, F)
    ref = np.array([fmm.compute_distance([[(int(a), [])]])[b] for a, b in zip(case["x1"], case["pred"])])
    ref /= case["sqrt_area"]
    mean = case["rep"]["mean"]
    # The heat method (t = h^2, as pyFM's default potpourri3d solver) underestimates short
    # distances: on this map (mean error ~0.05) it is 7-8% below fast marching in the mean (and
    # within 2% of it for long distances: see the Rust tests on the sphere and the grid).
    assert 0.88 * ref.mean() < mean <= 1.01 * ref.mean(), (mean, ref.mean())
    # SciPy Dijkstra on the edge graph: an upper bound of the geodesic distance (paths along
    # edges), a few % above it on this mesh.
    e = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    w = np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1)
    g = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(len(V), len(V))).tocsr()
    g = g.maximum(g.T)
    src, inv = np.unique(case["x1"], return_inverse=True)
    dj = csgraph.dijkstra(g, indices=src)[inv, case["pred"]] / case["sqrt_area"]
    assert mean <= dj.mean() and mean > 0.85 * dj.mean(), (mean, dj.mean())
