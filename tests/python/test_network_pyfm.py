"""fm-network against pyFM 1.3.1's FMN (consistent latent basis, CCLB, Consistent ZoomOut) on the
same inputs, and Consistent ZoomOut against pairwise fm-zoomout on FAUST_r.

Inputs: 6 FAUST_r shapes (tr_reg_000..005, one subject), spectra by fm-eigs (k = 40), and for
every ordered pair (i, j) a functional map C_ij (K = 10) fitted by least squares to the
ground-truth correspondences of the .vts files; 30 % of the edges (9 of 30, fixed) use the
left-right symmetric ground truth (.sym.vts) instead: a flipped map.

- parity: pyFM's FMN fed exactly these spectra (mesh objects carrying our eigenpairs and mass)
  and maps: CCLB eigenvalues equal (1e-6 relative), the edges' point maps agree on >= 95 % of
  vertices; after Consistent ZoomOut (adjacency weights, isometric, no subsample, 10 -> 30 by 5)
  the final point maps agree on >= 95 % of vertices. The times of both are printed.
- accuracy: on the same inputs, the network's mean geodesic error is at most half the input
  maps' and not above pairwise ZoomOut's (fm-zoomout 10 -> 30 by 5 per edge), and lower than
  it on the flipped pairs.
"""
import json
import time
import types

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from conftest import SHARED, needs_shared, run, tool

FR = SHARED / "faust_r_5k"
NAMES = [f"tr_reg_{i:03d}" for i in range(6)]
K, KF, STEP = 10, 30, 5
PAIRS = [(i, j) for i in range(6) for j in range(6) if i != j]
FLIPPED = set(PAIRS[::10][:3] + PAIRS[3::10][:3] + PAIRS[7::10][:3])  # 9 of 30


def vts(name, sym=False):
    return np.loadtxt(FR / "corres" / f"{name}{'.sym' if sym else ''}.vts", dtype=np.int64) - 1


def edge_graph(v, f):
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    n = len(v)
    g = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    return g.maximum(g.T)


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    if not SHARED.exists():
        pytest.skip("../shared/data not present")
    d = tmp_path_factory.mktemp("network")
    specs = []
    for n in NAMES:
        s = d / f"{n}.npz"
        run([tool("fm-eigs"), str(FR / f"{n}.off"), "-k", "40", "-o", str(s), "-q"])
        specs.append(s)
    (d / "shapes.txt").write_text("".join(f"{s.name}\n" for s in specs))
    z = [np.load(s) for s in specs]
    maps, lines = {}, []
    for i, j in PAIRS:
        # C_ij (j x i): least squares Phi_j[vb] C^T ~ Phi_i[va] on the template points.
        va, vb = vts(NAMES[i]), vts(NAMES[j], sym=(i, j) in FLIPPED)
        a, b = z[i]["evecs"][va, :K], z[j]["evecs"][vb, :K]
        c = np.linalg.lstsq(b, a, rcond=None)[0]  # (K, K) = pinv(b) a
        maps[(i, j)] = c
        np.save(d / f"C_{i}_{j}.npy", c)
        lines.append(f"{i} {j} C_{i}_{j}.npy\n")
    (d / "edges.txt").write_text("".join(lines))
    return types.SimpleNamespace(dir=d, specs=specs, z=z, maps=maps)


def mock_mesh(z):
    # What FMN reads of a mesh: eigenpairs, the mass A, the vertex count.
    return types.SimpleNamespace(eigenvalues=z["evals"].copy(), eigenvectors=z["evecs"].copy(), A=sp.diags(z["mass"]).tocsc(), n_vertices=len(z["mass"]))


def fmn(net):
    pytest.importorskip("pyFM")
    from pyFM.FMN import FMN

    f = FMN([mock_mesh(z) for z in net.z], maps_dict={k: v.copy() for k, v in net.maps.items()})
    return f


def run_net(net, out, *extra):
    t0 = time.perf_counter()
    run([tool("fm-network"), "--shapes", str(net.dir / "shapes.txt"), "--edges", str(net.dir / "edges.txt"), "-k", str(K), "-o", str(out), "-q", *map(str, extra)])
    return time.perf_counter() - t0


def test_cclb_and_point_maps_match_pyfm(net):
    f = fmn(net)
    f.set_weights(weight_type="adjacency")
    f.compute_W(M=K)
    f.compute_CLB()
    f.compute_CCLB(K, verbose=False)
    f.compute_p2p(complete=True)
    out = net.dir / "plain"
    run_net(net, out, "--cclb", K)
    rep = json.loads((out / "report.json").read_text())
    ours = np.array(rep["cclb_evals"])
    ref = f.cclb_eigenvalues
    assert np.abs(ours - ref).max() <= 1e-6 * np.abs(ref).max(), (ours, ref)
    agree = [np.mean(np.load(out / f"p2p_{i}_{j}.npy") == f.p2p[(i, j)]) for i, j in PAIRS]
    assert min(agree) >= 0.95, agree
    # CSD eigenvalues (basis-independent up to the CCLB's sign/rotation ambiguity).
    csd = np.load(out / "csd.npz")
    for i in range(len(NAMES)):
        a, c = f.get_CSD(i)
        assert np.allclose(np.sort(np.linalg.eigvalsh(csd["area"][i])), np.sort(np.linalg.eigvalsh(a)), atol=1e-6)


def test_consistent_zoomout_matches_pyfm(net):
    f = fmn(net)
    # pyFM resets its p2p when it converts them to maps: keep each iteration's.
    kept, orig = [], f.compute_p2p
    f.compute_p2p = lambda *a, **kw: (orig(*a, **kw), kept.append(dict(f.p2p)))[0]
    t0 = time.perf_counter()
    f.zoomout_refine(nit=(KF - K) // STEP, step=STEP, subsample=0, isometric=True, weight_type="adjacency", cclb_ratio=0.9)
    t_pyfm = time.perf_counter() - t0
    out = net.dir / "czo"
    t_ours = run_net(net, out, "--zoomout-iters", (KF - K) // STEP, "--step", STEP, "--pairs", "edges")
    assert len(kept) == (KF - K) // STEP
    agree = [np.mean(np.load(out / f"p2p_{i}_{j}.npy") == kept[-1][(i, j)]) for i, j in PAIRS]
    print(f"\nConsistent ZoomOut {K}->{KF}, 6 shapes, 30 edges: fm-network {t_ours:.2f} s (incl. I/O), pyFM FMN {t_pyfm:.2f} s; p2p agreement min {min(agree):.4f} mean {np.mean(agree):.4f}")
    assert min(agree) >= 0.95, agree
    c_ours = np.load(out / "C_0_1.npy")
    assert c_ours.shape == (KF, KF)
    assert np.abs(c_ours - f.maps[(0, 1)]).max() < 0.05


def test_consistent_zoomout_beats_pairwise_zoomout(net):
    out = net.dir / "acc"
    run_net(net, out, "--zoomout-iters", (KF - K) // STEP, "--step", STEP, "--pairs", "edges")
    # Pairwise ZoomOut from the same maps.
    pw = net.dir / "pairwise"
    pw.mkdir(exist_ok=True)
    for i, j in PAIRS:
        run([tool("fm-zoomout"), str(net.specs[i]), str(net.specs[j]), str(net.dir / f"C_{i}_{j}.npy"), "--k-final", str(KF), "--step", str(STEP), "-o", str(pw / f"C_{i}_{j}.npy"), "--p2p-out", str(pw / f"p2p_{i}_{j}.npy"), "-q"])
        run([tool("fm-p2p"), str(net.specs[i]), str(net.specs[j]), str(net.dir / f"C_{i}_{j}.npy"), "-o", str(pw / f"in_{i}_{j}.npy")])
    # Geodesic errors on shape i (Dijkstra on its edge graph), 500 template points per pair.
    sel = np.linspace(0, 4999, 500).astype(int)
    dists = {}
    errs = {"input": {}, "pairwise": {}, "network": {}}
    for i, j in PAIRS:
        if i not in dists:
            v, fc = net.z[i]["vertices"], net.z[i]["faces"]
            area = 0.5 * np.linalg.norm(np.cross(v[fc[:, 1]] - v[fc[:, 0]], v[fc[:, 2]] - v[fc[:, 0]]), axis=1).sum()
            src = np.unique(vts(NAMES[i])[sel])
            dists[i] = (src, dijkstra(edge_graph(v, fc), indices=src), np.sqrt(area))
        src, d, sa = dists[i]
        x1, x2 = vts(NAMES[i])[sel], vts(NAMES[j])[sel]
        row = np.searchsorted(src, x1)
        for key, path in [("input", pw / f"in_{i}_{j}.npy"), ("pairwise", pw / f"p2p_{i}_{j}.npy"), ("network", out / f"p2p_{i}_{j}.npy")]:
            p = np.load(path)
            errs[key][(i, j)] = d[row, p[x2]].mean() / sa
    mean = {k: np.mean(list(v.values())) for k, v in errs.items()}
    flip = {k: np.mean([v[e] for e in FLIPPED]) for k, v in errs.items()}
    print(f"\nmean geodesic error (30 edges, 9 flipped): input {mean['input']:.4f}, pairwise ZoomOut {mean['pairwise']:.4f}, Consistent ZoomOut {mean['network']:.4f}; flipped edges: input {flip['input']:.4f}, pairwise {flip['pairwise']:.4f}, network {flip['network']:.4f}")
    assert mean["network"] <= 0.5 * mean["input"], mean
    assert mean["network"] <= mean["pairwise"], mean
    assert flip["network"] < flip["pairwise"], flip
