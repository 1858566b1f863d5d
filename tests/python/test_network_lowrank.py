"""fm-network's two repairs of a network with wrong edges, against the ground truth: the latent
basis (default) and --lowrank (convex low-rank recovery, course eq. 5.4).

10 FAUST_r shapes (tr_reg_000..009), spectra by fm-eigs (k = 20), every ordered pair (90 edges)
a functional map C_ij (K = 10) fitted by least squares to the ground-truth correspondences
(.vts); 30 % of the edges (27, fixed) fitted to the left-right symmetric ground truth
(.sym.vts) instead: flipped maps. Point maps of the input: nearest neighbours of C_ij.
Error: mean geodesic distance (Dijkstra on the edge graph) on shape i between the map's image
and the true one, over 300 template points per pair, divided by sqrt(area).

- both repairs: mean error over the 90 pairs at most half the input's, and on the flipped
  edges at most half the input's flipped-edge error.
"""
import functools
import json

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from conftest import SHARED, run, tool

FR = SHARED / "faust_r_5k"
N = 10
NAMES = [f"tr_reg_{i:03d}" for i in range(N)]
K = 10
PAIRS = [(i, j) for i in range(N) for j in range(N) if i != j]
FLIPPED = set(PAIRS[::10] + PAIRS[3::10] + PAIRS[7::10])  # 27 of 90


@functools.lru_cache(maxsize=None)
def vts(name, sym=False):
    return np.loadtxt(FR / "corres" / f"{name}{'.sym' if sym else ''}.vts", dtype=np.int64) - 1


def edge_graph(v, f):
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    g = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(len(v), len(v))).tocsr()
    return g.maximum(g.T)


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    if not FR.exists():
        pytest.skip("../shared/data/faust_r_5k not present")
    assert len(FLIPPED) == 27
    d = tmp_path_factory.mktemp("lowrank")
    specs = []
    for n in NAMES:
        s = d / f"{n}.npz"
        run([tool("fm-eigs"), str(FR / f"{n}.off"), "-k", "20", "-o", str(s), "-q"])
        specs.append(s)
    (d / "shapes.txt").write_text("".join(f"{s.name}\n" for s in specs))
    z = [np.load(s) for s in specs]
    lines = []
    for i, j in PAIRS:
        va, vb = vts(NAMES[i]), vts(NAMES[j], sym=(i, j) in FLIPPED)
        c = np.linalg.lstsq(z[j]["evecs"][vb, :K], z[i]["evecs"][va, :K], rcond=None)[0]
        np.save(d / f"C_{i}_{j}.npy", c)
        lines.append(f"{i} {j} C_{i}_{j}.npy\n")
        # Input point map: for each vertex of j the nearest of Phi_i C_ij^T (pyFM's FM_to_p2p).
        np.save(d / f"in_{i}_{j}.npy", cKDTree(z[i]["evecs"][:, :K] @ c.T).query(z[j]["evecs"][:, :K])[1])
    (d / "edges.txt").write_text("".join(lines))
    sel = np.linspace(0, 4999, 300).astype(int)
    geo = {}
    for i in range(N):
        v, fc = z[i]["vertices"], z[i]["faces"]
        area = 0.5 * np.linalg.norm(np.cross(v[fc[:, 1]] - v[fc[:, 0]], v[fc[:, 2]] - v[fc[:, 0]]), axis=1).sum()
        src = np.unique(vts(NAMES[i])[sel])
        geo[i] = (src, dijkstra(edge_graph(v, fc), indices=src), np.sqrt(area))

    def err(path_of):
        e = {}
        for i, j in PAIRS:
            src, dist, sa = geo[i]
            x1, x2 = vts(NAMES[i])[sel], vts(NAMES[j])[sel]
            p = np.load(path_of(i, j))
            e[(i, j)] = dist[np.searchsorted(src, x1), p[x2]].mean() / sa
        return np.mean(list(e.values())), np.mean([e[p] for p in FLIPPED])

    return d, err


@pytest.mark.parametrize("method", ["clb", "lowrank"])
def test_the_repair_halves_the_error_of_a_network_with_flipped_edges(net, method):
    d, err = net
    out = d / method
    extra = ["--lowrank"] if method == "lowrank" else []
    run([tool("fm-network"), "--shapes", str(d / "shapes.txt"), "--edges", str(d / "edges.txt"), "-k", str(K), "-o", str(out), "-q", *extra])
    rep = json.loads((out / "report.json").read_text())
    if method == "lowrank":
        assert rep["lowrank"]["residual"] <= 1e-7 and rep["lowrank"]["rank"] >= K, rep["lowrank"]
    e_in, f_in = err(lambda i, j: d / f"in_{i}_{j}.npy")
    e_out, f_out = err(lambda i, j: out / f"p2p_{i}_{j}.npy")
    print(f"\n{method}: mean geodesic error over 90 pairs (27 flipped): input {e_in:.4f} -> {e_out:.4f}; flipped edges {f_in:.4f} -> {f_out:.4f}")
    assert e_out <= 0.5 * e_in, (e_in, e_out)
    assert f_out <= 0.5 * f_in, (f_in, f_out)
