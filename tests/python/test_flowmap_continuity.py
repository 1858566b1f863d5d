"""fm-flowmap on the bundled FAUST_r pair (shape 1 = tr_reg_000, shape 2 = tr_reg_001), with
T0 = fm-p2p of a ZoomOut map and C12 = that ZoomOut map: the geodesic error (fm-eval against the
.vts ground truth) is not above T0's and the map is more continuous by pyFM's own
`pyFM.eval.continuity` (mean over the edges (u, v) of shape 2 of d1(T(u), T(v)) / d2(u, v)).

The geodesic distances handed to pyFM come from potpourri3d's heat method (an independent
implementation), evaluated lazily: pyFM only indexes D[(rows, cols)], so a dense n x n matrix is
not needed.
"""
import json
import warnings

import numpy as np
import potpourri3d as pp3d
import pytest

from conftest import DATA, run, tool

FR = DATA / "faust_r"
A, B = "tr_reg_000", "tr_reg_001"


class LazyGeodesics:
    """D[(i, j)] for index arrays i, j: heat-method distances, one solve per distinct source."""

    def __init__(self, V, F):
        self.solver = pp3d.MeshHeatMethodDistanceSolver(V, F)
        self.rows = {}

    def __getitem__(self, ij):
        i, j = ij
        out = np.empty(len(i))
        for n, (s, t) in enumerate(zip(i, j)):
            s = int(s)
            if s not in self.rows:
                self.rows[s] = self.solver.compute_distance(s)
            out[n] = self.rows[s][t]
        return out


def edges(F):
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


@pytest.fixture(scope="module")
def maps(tmp_path_factory):
    d = tmp_path_factory.mktemp("flowcont")
    p = lambda n: str(d / n)
    run([tool("fm-eigs"), str(FR / f"{A}.off"), "-k", "100", "-q", "-o", p("s1.npz")])
    run([tool("fm-eigs"), str(FR / f"{B}.off"), "-k", "100", "-q", "-o", p("s2.npz")])
    run([tool("fm-descriptors"), p("s1.npz"), "--kind", "wks", "-o", p("d1.npy")])
    run([tool("fm-descriptors"), p("s2.npz"), "--kind", "wks", "-o", p("d2.npy")])
    run([tool("fm-solve"), p("s1.npz"), p("s2.npz"), "--descr1", p("d1.npy"), "--descr2", p("d2.npy"), "-k", "50", "-o", p("c50.npy")])
    run([tool("fm-zoomout"), p("s1.npz"), p("s2.npz"), p("c50.npy"), "--k-final", "100", "-o", p("c12.npy")])
    run([tool("fm-p2p"), p("s1.npz"), p("s2.npz"), p("c12.npy"), "-o", p("t0.npy")])
    run([tool("fm-flowmap"), p("s1.npz"), p("s2.npz"), p("c12.npy"), "--init", p("t0.npy"), "-o", p("flow.npy"), "-q"])
    return d


def evaluate(d, name):
    """fm-eval's (geodesic error, continuity) of a map."""
    r = run([tool("fm-eval"), str(FR / f"{A}.off"), str(d / name), "--gt", str(FR / "corres" / f"{A}.vts"),
             str(FR / "corres" / f"{B}.vts"), "--continuity", str(FR / f"{B}.off"), "-q"])
    rep = json.loads(r.stdout)
    return rep["mean"], rep["continuity"]["mean"]


def test_error_not_worse_and_more_continuous(maps):
    warnings.simplefilter("ignore", DeprecationWarning)
    from pyFM.eval import continuity

    V1, F1 = pp3d.read_mesh(str(FR / f"{A}.off"))
    V2, F2 = pp3d.read_mesh(str(FR / f"{B}.off"))
    D1, D2 = LazyGeodesics(V1, F1), LazyGeodesics(V2, F2)
    E = edges(F2)
    t0, flow = np.load(maps / "t0.npy"), np.load(maps / "flow.npy")
    assert flow.shape == t0.shape == (len(V2),) and flow.min() >= 0 and flow.max() < len(V1)
    c0, c1 = continuity(t0, D1, D2, E), continuity(flow, D1, D2, E)
    (e0, f0), (e1, f1) = evaluate(maps, "t0.npy"), evaluate(maps, "flow.npy")
    print(f"error {e0:.5f} -> {e1:.5f}; pyFM continuity {c0:.4f} -> {c1:.4f} (fm-eval {f0:.4f} -> {f1:.4f}); "
          f"{np.sum(flow != t0)} vertices changed")
    # fm-eval --continuity is the same quantity (its own heat method): within 0.3 %.
    assert abs(f0 - c0) < 3e-3 * c0 and abs(f1 - c1) < 3e-3 * c1, (c0, f0, c1, f1)
    # No tolerance: the flow's map must be at least as accurate as T0.
    assert e1 <= e0, (e0, e1)
    # pyFM's measure is 1 for an isometry; T0 (nearest neighbours in the embedding) jitters
    # above it. Ask for a clear gain (measured: 1.2716 -> 1.20 under the default --refine precise).
    assert c1 < c0 - 0.03, (c0, c1)
    assert c1 > 0.8  # not a collapse (a constant map has continuity 0)
