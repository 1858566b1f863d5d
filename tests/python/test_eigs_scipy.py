"""fm-eigs against scipy.sparse.linalg.eigsh (what pyFM's TriMesh.process calls) on a real mesh."""
import subprocess

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from threadpoolctl import threadpool_limits

from conftest import DATA, SHARED, run, tool, write_off

K = 100


def real_mesh():
    for p in (SHARED / "faust_r_5k" / "tr_reg_000.off", DATA / "faust_r" / "tr_reg_000.off"):
        if p.exists():
            return p
    pytest.skip("no real mesh (../shared/data or data/faust_r)")


def load_laplacian(path):
    z = np.load(path)
    W = sp.csc_matrix((z["W_data"], z["W_indices"], z["W_indptr"]), shape=tuple(z["W_shape"]))
    return W, z["M"], z


def read_off(path):
    lines = [l for l in open(path).read().split("\n") if l.strip() and not l.startswith("#")]
    assert lines[0].strip() == "OFF"
    nv, nf, _ = map(int, lines[1].split())
    v = np.array([list(map(float, l.split()[:3])) for l in lines[2 : 2 + nv]])
    f = np.array([list(map(int, l.split()[1:4])) for l in lines[2 + nv : 2 + nv + nf]])
    return v, f


def clusters(evals, rel=1e-4):
    """Index groups of (nearly) repeated eigenvalues."""
    groups, cur = [], [0]
    for i in range(1, len(evals)):
        if evals[i] - evals[i - 1] <= rel * max(abs(evals[i]), 1.0):
            cur.append(i)
        else:
            groups.append(cur)
            cur = [i]
    groups.append(cur)
    return groups


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    mesh = real_mesh()
    tmp = tmp_path_factory.mktemp("eigs")
    lap = tmp / "L.npz"
    run([tool("fm-laplace"), str(mesh), "-o", str(lap)])
    W, m, _ = load_laplacian(lap)
    M = sp.diags(m).tocsc()
    with threadpool_limits(1):  # unpinned OpenBLAS oversubscribes the shared cores
        ref_vals, ref_vecs = sla.eigsh(W, k=K, M=M, sigma=-0.01)
    order = np.argsort(ref_vals)
    ref_vals, ref_vecs = ref_vals[order], ref_vecs[:, order]
    spec = tmp / "spec.npz"
    run([tool("fm-eigs"), str(lap), "-k", str(K), "-o", str(spec)])
    s = np.load(spec)
    return dict(mesh=mesh, tmp=tmp, W=W, m=m, M=M, ref_vals=ref_vals, ref_vecs=ref_vecs, s=s, lap=lap)


def test_eigenvalues_match_scipy(solved):
    ev, ref = solved["s"]["evals"], solved["ref_vals"]
    assert ev.shape == (K,)
    assert np.all(np.diff(ev) >= 0)
    assert abs(ev[0]) < 1e-8 and abs(ref[0]) < 1e-8
    rel = np.abs(ev[1:] - ref[1:]) / np.abs(ref[1:])
    assert rel.max() < 1e-8, rel.max()


def test_orthonormal_and_residuals(solved):
    s, W, M, m = solved["s"], solved["W"], solved["M"], solved["m"]
    phi, ev = s["evecs"], s["evals"]
    assert phi.shape == (W.shape[0], K)
    np.testing.assert_array_equal(s["mass"], m)
    G = phi.T @ (M @ phi)
    assert np.abs(G - np.eye(K)).max() < 1e-10
    R = W @ phi - (M @ phi) * ev
    # ||r||_{M^-1} / (lambda_k + shift), phi M-normalised.
    res = np.sqrt(((R**2) / m[:, None]).sum(0)) / (ev[-1] + 0.01)
    assert res.max() < 1e-8, res.max()
    # The same measure for scipy's pairs, for scale (not asserted beyond sanity).
    Rr = W @ solved["ref_vecs"] - (M @ solved["ref_vecs"]) * solved["ref_vals"]
    assert np.sqrt(((Rr**2) / m[:, None]).sum(0)).max() / (ev[-1] + 0.01) < 1e-6


def test_subspaces_match_scipy(solved):
    s, M = solved["s"], solved["M"]
    phi, ref = s["evecs"], solved["ref_vecs"]
    groups = clusters(solved["ref_vals"])
    # Drop a last group that might be cut by k.
    if len(groups) > 1 and len(groups[-1]) > 1:
        groups = groups[:-1]
    worst = 0.0
    for g in groups:
        a = phi[:, g]
        b = ref[:, g] / np.sqrt(np.einsum("ij,ij->j", ref[:, g], M @ ref[:, g]))
        # Principal angles in the M inner product: singular values of A^T M B.
        sv = np.linalg.svd(a.T @ (M @ b), compute_uv=False)
        worst = max(worst, np.sqrt(max(0.0, 1.0 - sv.min() ** 2)))
    assert worst < 1e-5, worst


def test_sign_convention(solved):
    phi = solved["s"]["evecs"]
    idx = np.abs(phi).argmax(axis=0)
    assert np.all(phi[idx, np.arange(K)] > 0)


def test_mesh_input_and_pipe_equal_npz_input(solved):
    mesh = solved["mesh"]
    lp = subprocess.run([tool("fm-laplace"), str(mesh)], capture_output=True, check=True)
    r = run([tool("fm-eigs"), "-", "-k", str(K)], input=lp.stdout)
    out = solved["tmp"] / "pipe.npz"
    out.write_bytes(r.stdout)
    p = np.load(out)
    np.testing.assert_array_equal(p["evals"], solved["s"]["evals"])
    np.testing.assert_array_equal(p["evecs"], solved["s"]["evecs"])
    direct = solved["tmp"] / "direct.npz"
    run([tool("fm-eigs"), str(mesh), "-k", str(K), "-o", str(direct), "--threads", "1"])
    d = np.load(direct)
    np.testing.assert_allclose(d["evals"], solved["s"]["evals"], rtol=1e-12, atol=1e-12)
    v, f = read_off(mesh)
    np.testing.assert_array_equal(d["vertices"], v)
    np.testing.assert_array_equal(d["faces"], f)


def test_full_mass_matches_scipy(solved):
    mesh = solved["mesh"]
    lap = solved["tmp"] / "Lfull.npz"
    run([tool("fm-laplace"), str(mesh), "--mass", "full", "-o", str(lap)])
    z = np.load(lap)
    W = sp.csc_matrix((z["W_data"], z["W_indices"], z["W_indptr"]), shape=tuple(z["W_shape"]))
    M = sp.csc_matrix((z["M_data"], z["M_indices"], z["M_indptr"]), shape=tuple(z["M_shape"]))
    k = 30
    with threadpool_limits(1):
        ref = np.sort(sla.eigsh(W, k=k, M=M, sigma=-0.01, return_eigenvectors=False))
    out = solved["tmp"] / "specfull.npz"
    run([tool("fm-eigs"), str(lap), "-k", str(k), "-o", str(out)])
    s = np.load(out)
    assert abs(s["evals"][0]) < 1e-8
    assert (np.abs(s["evals"][1:] - ref[1:]) / ref[1:]).max() < 1e-8
    phi = s["evecs"]
    assert np.abs(phi.T @ (M @ phi) - np.eye(k)).max() < 1e-10


def test_isolated_vertex_and_degenerate_face(solved, tmp_path):
    v, f = read_off(solved["mesh"])
    a, b = f[0][0], f[0][1]
    mid = 0.5 * (v[a] + v[b])
    v2 = np.vstack([v, mid, [10.0, 10.0, 10.0]])  # vertex n: on a zero-area face; n+1: isolated
    f2 = np.vstack([f, [a, b, len(v)]])
    p = tmp_path / "bad.off"
    write_off(p, v2, f2)
    out = tmp_path / "bad.npz"
    r = subprocess.run([tool("fm-eigs"), str(p), "-k", "20", "-o", str(out)], capture_output=True)
    assert r.returncode == 0, r.stderr
    err = r.stderr.decode()
    assert "zero mass" in err and "warning" in err
    s = np.load(out)
    assert s["evecs"].shape == (len(v2), 20)
    assert np.all(s["evecs"][len(v) :] == 0)
    # The rest of the problem is the original mesh's: same eigenvalues.
    ref = solved["s"]["evals"][:20]
    assert abs(s["evals"][0]) < 1e-8
    assert (np.abs(s["evals"][1:] - ref[1:]) / ref[1:]).max() < 1e-8


def test_bad_inputs(tmp_path):
    tet = tmp_path / "tet.off"
    write_off(tet, np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]), np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    out = tmp_path / "o.npz"
    r = subprocess.run([tool("fm-eigs"), str(tet), "-k", "4", "-o", str(out)], capture_output=True)
    assert r.returncode == 1
    assert "k = 4 must be smaller than the number of vertices (4)" in r.stderr.decode()
    assert not out.exists()
    r = subprocess.run([tool("fm-eigs"), str(tet), "-k", "3", "-o", str(out)], capture_output=True)
    assert r.returncode == 0, r.stderr
    s = np.load(out)
    assert abs(s["evals"][0]) < 1e-12 and s["evals"][1] > 0
    garbage = tmp_path / "g.npz"
    garbage.write_bytes(b"PK\x03\x04 not a zip")
    r = subprocess.run([tool("fm-eigs"), str(garbage), "-k", "3", "-o", str(out) + "x"], capture_output=True)
    assert r.returncode == 1 and "g.npz" in r.stderr.decode()
    assert len(r.stderr.decode().strip().splitlines()) == 1
