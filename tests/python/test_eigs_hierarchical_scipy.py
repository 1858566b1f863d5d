"""fm-eigs --method hierarchical against scipy.sparse.linalg.eigsh (pyFM's solver) on a real mesh."""
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from threadpoolctl import threadpool_limits

from conftest import run, tool
from test_eigs_scipy import clusters, load_laplacian, real_mesh

K = 20


def test_hierarchical_matches_scipy(tmp_path):
    lap = tmp_path / "L.npz"
    run([tool("fm-laplace"), str(real_mesh()), "-o", str(lap)])
    W, m, _ = load_laplacian(lap)
    M = sp.diags(m).tocsc()
    with threadpool_limits(1):
        ref_vals, ref_vecs = sla.eigsh(W, k=K + 1, M=M, sigma=-0.01)
    order = np.argsort(ref_vals)
    ref_vals, ref_vecs = ref_vals[order][:K], ref_vecs[:, order][:, :K]
    spec = tmp_path / "spec.npz"
    r = run([tool("fm-eigs"), str(lap), "-k", str(K), "--method", "hierarchical", "--stats", "-q", "-o", str(spec)])
    assert 'method: "hierarchical"' in r.stderr.decode(), r.stderr.decode()
    s = np.load(spec)
    ev, phi = s["evals"], s["evecs"]
    assert abs(ev[0]) < 1e-8
    assert (np.abs(ev[1:] - ref_vals[1:]) / ref_vals[1:]).max() < 1e-8
    assert np.abs(phi.T @ (M @ phi) - np.eye(K)).max() < 1e-10
    R = W @ phi - (M @ phi) * ev
    assert (np.sqrt(((R**2) / m[:, None]).sum(0)) / (ev[-1] + 0.01)).max() < 1e-8
    groups = clusters(ref_vals)
    if len(groups) > 1 and len(groups[-1]) > 1:
        groups = groups[:-1]
    for g in groups:
        b = ref_vecs[:, g] / np.sqrt(np.einsum("ij,ij->j", ref_vecs[:, g], M @ ref_vecs[:, g]))
        sv = np.linalg.svd(phi[:, g].T @ (M @ b), compute_uv=False)
        assert np.sqrt(max(0.0, 1.0 - sv.min() ** 2)) < 1e-5
