"""fm-network --weights icsm against SciPy and pyFM 1.3.1 on pyFM's own example network:
camel_gallop (10 frames, ~5000 vertices each, 30 noisy point maps; pyFM's
examples/functional_map_network/FMN_base.ipynb).

Spectra by fm-eigs (k = 80), fed to both sides (pyFM gets mesh objects carrying our eigenpairs
and mass). The file `a_to_b` has a line per vertex of frame a giving a vertex of frame b: the
notebook's p2p_21 with mesh2 = a, so it is edge (b-1, a-1) of the network, our `p2p_ij` with
i = b-1, j = a-1, turned into C_ij at K = 30 on both sides.

- the ICSM linear program: the 3-cycles and their costs recomputed here in NumPy from pyFM's
  definition, the LP solved by SciPy's linprog (HiGHS dual simplex, what pyFM calls, and
  interior point): our x and objective equal (1e-9 relative), and pyFM's set_weights("icsm")
  weights equal ours (1e-9).
- the notebook run: FMN(K = 30).compute_CCLB(m = 20) with ICSM weights: CCLB eigenvalues equal
  (1e-6 relative); zoomout_refine(nit = 2 here, 10 in scripts/bench_network.py, step = 5, subsample = 3000, isometric, icsm,
  cclb_ratio = 0.9) fed our farthest point samples (fm-network's subsample.npy): the final point
  maps agree on >= 95 % of vertices, and every iteration's ICSM weights agree (1e-6).
"""
import json
import re
import time
import types

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from conftest import SHARED, run, tool

CAMEL = SHARED / "pyfm-examples" / "camel_gallop"
K, M_CCLB, NIT, STEP, SUB = 30, 20, 10, 5, 3000
# The notebook's nit = 10 takes pyFM ~5 min here: the test runs its first 2 iterations (one on
# the subsample, the last on all vertices); `make bench-network` runs all 10 and checks the same.
NIT_TEST = 2


@pytest.fixture(scope="module")
def camel(tmp_path_factory):
    if not CAMEL.exists():
        pytest.skip("../shared/data/pyfm-examples/camel_gallop not present")
    d = tmp_path_factory.mktemp("camel")
    specs = []
    for a in range(1, 11):
        s = d / f"camel{a:02d}.npz"
        run([tool("fm-eigs"), str(CAMEL / f"camel-gallop-{a:02d}.off"), "-k", str(K + NIT * STEP), "-o", str(s), "-q"])
        specs.append(s)
    (d / "shapes.txt").write_text("".join(f"{s.name}\n" for s in specs))
    z = [dict(np.load(s)) for s in specs]
    lines, p2p = [], {}
    for f in sorted((CAMEL / "maps").iterdir()):
        a, b = map(int, re.fullmatch(r"(\d+)_to_(\d+)", f.name).groups())
        i, j = b - 1, a - 1
        p2p[(i, j)] = np.loadtxt(f, dtype=np.int64)
        lines.append(f"{i} {j} {f}\n")
    (d / "edges.txt").write_text("".join(lines))
    return types.SimpleNamespace(dir=d, z=z, p2p=p2p)


def mock_mesh(z):
    return types.SimpleNamespace(eigenvalues=z["evals"].copy(), eigenvectors=z["evecs"].copy(), A=sp.diags(z["mass"]).tocsc(), n_vertices=len(z["mass"]))


def fmn(camel):
    pytest.importorskip("pyFM")
    from pyFM.FMN import FMN
    import pyFM.spectral as spectral

    meshes = [mock_mesh(z) for z in camel.z]
    maps = {(i, j): spectral.mesh_p2p_to_FM(p, meshes[i], meshes[j], dims=K) for (i, j), p in camel.p2p.items()}
    return FMN(meshes, maps_dict=maps), maps


def run_net(camel, out, *extra):
    t0 = time.perf_counter()
    run([tool("fm-network"), "--shapes", str(camel.dir / "shapes.txt"), "--edges", str(camel.dir / "edges.txt"), "-k", str(K), "--weights", "icsm", "-o", str(out), "-q", *map(str, extra)])
    return time.perf_counter() - t0


def check_lp(rep, maps, n):
    """The report's ICSM LP against SciPy's linprog on cycles and costs recomputed here."""
    ic = rep["icsm"]
    # Edges in the order of EDGES.txt (= the report's edge list).
    edges = [(e["i"], e["j"]) for e in rep["edges"]]
    at = {e: x for x, e in enumerate(edges)}
    # Every directed 3-cycle once, and its cost (pyFM's definition), here in NumPy.
    cycles, costs = [], []
    for i in range(n):
        for j in range(n):
            for k in range(n):
                if len({i, j, k}) == 3 and i == min(i, j, k) and (i, j) in at and (j, k) in at and (k, i) in at:
                    a, b, c = maps[(i, j)], maps[(j, k)], maps[(k, i)]
                    I = np.eye(K)
                    costs.append(max(np.linalg.norm(a @ b @ c - I), np.linalg.norm(b @ c @ a - I), np.linalg.norm(c @ a @ b - I)))
                    cycles.append((at[(i, j)], at[(j, k)], at[(k, i)]))
    assert len(cycles) >= 6
    ours = {tuple(sorted([at[(c[0], c[1])], at[(c[1], c[2])], at[(c[2], c[0])]])): v for c, v in zip(ic["cycles"], ic["cycle_costs"])}
    assert len(ours) == len(cycles)
    for c, v in zip(cycles, costs):
        assert abs(ours[tuple(sorted(c))] - v) <= 1e-9 * max(1.0, v)
    A = np.zeros((len(cycles), len(edges)))
    for r, c in enumerate(cycles):
        A[r, list(c)] = 1
    col = A.T @ np.array(costs)
    w = np.where(col > 0, 1 / np.where(col > 0, col, 1), 0)
    for method in ["highs-ds", "highs-ipm"]:
        res = linprog(w, A_ub=-A, b_ub=-np.array(costs), bounds=(0, None), method=method)
        assert res.status == 0
        x = np.array(ic["x"])
        assert abs(ic["objective"] - res.fun) <= 1e-9 * abs(res.fun), (method, ic["objective"], res.fun)
        if method == "highs-ds":
            assert np.abs(x - res.x).max() <= 1e-9 * np.abs(res.x).max(), (method, np.abs(x - res.x).max())
    return edges


def test_icsm_lp_matches_scipy_linprog_on_a_complete_network(camel, tmp_path):
    # Every ordered pair of 8 shapes (56 edges, 112 3-cycles): C_ij = R_j R_i^T plus noise of
    # varied size (fixed seed), so the cycle costs spread.
    rng = np.random.default_rng(7)
    n = 8
    R = [np.linalg.qr(rng.standard_normal((K, K)))[0] for _ in range(n)]
    maps, lines = {}, []
    for i in range(n):
        for j in range(n):
            if i != j:
                c = R[j] @ R[i].T + rng.uniform(0.01, 0.3) * rng.standard_normal((K, K)) / np.sqrt(K)
                maps[(i, j)] = c
                np.save(tmp_path / f"C_{i}_{j}.npy", c)
                lines.append(f"{i} {j} C_{i}_{j}.npy\n")
    (tmp_path / "edges.txt").write_text("".join(lines))
    (tmp_path / "shapes.txt").write_text("".join(f"{camel.dir / f'camel{a:02d}.npz'}\n" for a in range(1, n + 1)))
    run([tool("fm-network"), "--shapes", str(tmp_path / "shapes.txt"), "--edges", str(tmp_path / "edges.txt"), "-k", str(K), "--weights", "icsm", "--pairs", "edges", "-o", str(tmp_path / "out"), "-q"])
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert len(rep["icsm"]["cycles"]) == 112
    check_lp(rep, maps, n)


def test_icsm_weights_and_cclb_match_pyfm(camel):
    _, maps = fmn(camel)
    out = camel.dir / "plain"
    run_net(camel, out, "--cclb", M_CCLB, "--pairs", "edges")
    rep = json.loads((out / "report.json").read_text())
    ic = rep["icsm"]
    edges = check_lp(rep, maps, 10)
    # pyFM's weights from its own cycles and LP.
    f, _ = fmn(camel)
    f.set_weights(weight_type="icsm")
    ref = np.array([f.weights[i, j] for i, j in edges])
    assert np.abs(np.array(ic["weights"]) - ref).max() <= 1e-9, np.abs(np.array(ic["weights"]) - ref).max()
    assert ref.min() < 0.9  # the weights do something on this network
    # CCLB with these weights (the notebook's compute_CCLB(m = 20)).
    f.compute_CCLB(M_CCLB, verbose=False)
    ev = np.array(rep["cclb_evals"])
    assert np.abs(ev - f.cclb_eigenvalues).max() <= 1e-6 * np.abs(f.cclb_eigenvalues).max(), (ev, f.cclb_eigenvalues)


def test_consistent_zoomout_icsm_matches_pyfm_notebook(camel):
    out = camel.dir / "czo"
    t_ours = run_net(camel, out, "--zoomout-iters", NIT_TEST, "--step", STEP, "--subsample", SUB, "--pairs", "edges")
    rep = json.loads((out / "report.json").read_text())
    sub = np.load(out / "subsample.npy")
    assert sub.shape == (10, SUB)
    f, _ = fmn(camel)
    kept, orig = [], f.compute_p2p
    f.compute_p2p = lambda *a, **kw: (orig(*a, **kw), kept.append(dict(f.p2p)))[0]
    wts, orig_w = [], f.set_weights
    f.set_weights = lambda *a, **kw: (orig_w(*a, **kw), wts.append(f.weights.copy()))[0]
    t0 = time.perf_counter()
    f.compute_CCLB(M_CCLB, verbose=False)
    f.zoomout_refine(nit=NIT_TEST, step=STEP, subsample=sub, isometric=True, weight_type="icsm", cclb_ratio=0.9)
    t_pyfm = time.perf_counter() - t0
    edges = [(e["i"], e["j"]) for e in rep["edges"]]
    assert len(wts) == NIT_TEST + 1 and len(rep["zoomout"]) == NIT_TEST
    for it, h in enumerate(rep["zoomout"]):
        ref = np.array([wts[it + 1][i, j] for i, j in edges])
        assert np.abs(np.array(h["weights"]) - ref).max() <= 1e-6, (it, np.abs(np.array(h["weights"]) - ref).max())
    agree = [np.mean(np.load(out / f"p2p_{i}_{j}.npy") == kept[-1][(i, j)]) for i, j in edges]
    print(f"\ncamel_gallop Consistent ZoomOut (icsm) {K}->{K + NIT_TEST * STEP}, 10 shapes, 30 edges: fm-network {t_ours:.2f} s, pyFM {t_pyfm:.2f} s; p2p agreement min {min(agree):.4f} mean {np.mean(agree):.4f}")
    assert min(agree) >= 0.95, agree
