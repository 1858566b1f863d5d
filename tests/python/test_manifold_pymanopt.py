"""fm-jointdiag's joint-diagonalisation energy minimised by pymanopt 2.2.1 (BSD-3, an independent
Riemannian optimiser): the same energy on St(k', k) x St(k', k), the same start P = Q = [I_k; 0],
pymanopt's ConjugateGradient with the numpy backend and explicit Euclidean gradients. The tool
runs on synthetic "spectra" whose eigenvectors are the identity (n = k', unit mass), so that
A = Phi1^T M1 F = F and B = G exactly; --no-normalize keeps A, B and the eigenvalues as given."""
import json

import numpy as np
import pytest

from conftest import run, tool

pymanopt = pytest.importorskip("pymanopt")
from pymanopt.manifolds import Product, Stiefel  # noqa: E402
from pymanopt.optimizers import ConjugateGradient  # noqa: E402


def problem(seed, kp, q):
    rng = np.random.default_rng(seed)
    l1 = np.sort(rng.uniform(0, 1, kp)); l1[0] = 0.0
    l2 = np.sort(l1 * (1 + 0.05 * rng.standard_normal(kp))); l2[0] = 0.0
    a = rng.standard_normal((kp, q)) / np.sqrt(kp)
    # B: A seen through a near-identity orthogonal map with sign flips and some noise.
    w, _ = np.linalg.qr(np.eye(kp) + 0.2 * rng.standard_normal((kp, kp)))
    b = w.T @ a + 0.05 * rng.standard_normal((kp, q)) / np.sqrt(kp)
    return np.abs(l1), np.abs(l2), a, b


def energy(kind, l1, l2, a, b, mu):
    def diag(lam, p):
        s = p.T @ (lam[:, None] * p)
        if kind == "trace":
            return np.trace(s), 2 * lam[:, None] * p
        off = s - np.diag(np.diag(s))
        return np.sum(off ** 2), 4 * (lam[:, None] * p) @ off

    def cost_grad(p, q):
        d1, g1 = diag(l1, p)
        d2, g2 = diag(l2, q)
        r = p.T @ a - q.T @ b
        return d1 + d2 + mu * np.sum(r ** 2), g1 + 2 * mu * a @ r.T, g2 - 2 * mu * b @ r.T

    return cost_grad


def write_spectrum(path, evals):
    kp = len(evals)
    np.savez(path, evals=evals, evecs=np.eye(kp), mass=np.ones(kp))


@pytest.mark.parametrize("kind", ["trace", "offdiag"])
def test_jointdiag_energy_matches_pymanopt_conjugate_gradient(tmp_path, kind):
    kp, k, q, mu = 30, 10, 40, 1.0
    l1, l2, a, b = problem(3, kp, q)
    cg = energy(kind, l1, l2, a, b, mu)
    manifold = Product([Stiefel(kp, k), Stiefel(kp, k)])

    @pymanopt.function.numpy(manifold)
    def cost(p, q_):
        return cg(p, q_)[0]

    @pymanopt.function.numpy(manifold)
    def egrad(p, q_):
        _, gp, gq = cg(p, q_)
        return [gp, gq]

    prob = pymanopt.Problem(manifold, cost, euclidean_gradient=egrad)
    x0 = np.eye(kp, k)
    # The trace energy has an isolated minimum (up to a joint rotation): both solvers run to a
    # small gradient. The off-diagonal penalty's infimum is degenerate (it tends to 0 along a set
    # of minimisers, so comparing objectives is ill-posed): both run 3000 iterations and ours
    # (L-BFGS) must end no higher than pymanopt's CG.
    iters = 20000 if kind == "trace" else 3000
    solver = "cg" if kind == "trace" else "lbfgs"
    opt = ConjugateGradient(max_iterations=iters, min_gradient_norm=1e-9, min_step_size=1e-16, verbosity=0)
    res = opt.run(prob, initial_point=[x0.copy(), x0.copy()])
    ref = float(res.cost)

    write_spectrum(tmp_path / "s1.npz", l1)
    write_spectrum(tmp_path / "s2.npz", l2)
    np.save(tmp_path / "a.npy", a)
    np.save(tmp_path / "b.npy", b)
    run([tool("fm-jointdiag"), str(tmp_path / "s1.npz"), str(tmp_path / "s2.npz"), "--f1", str(tmp_path / "a.npy"),
         "--f2", str(tmp_path / "b.npy"), "-k", str(k), "--k-prime", str(kp), "--mu", str(mu), "--energy", kind,
         "--no-normalize", "--solver", solver, "--gtol", "1e-6" if kind == "trace" else "1e-9", "--max-iter", str(iters), "-q",
         "-o", str(tmp_path / "bases.npz"), "--report", str(tmp_path / "r.json")])
    rep = json.loads((tmp_path / "r.json").read_text())
    z = np.load(tmp_path / "bases.npz")
    p, qq = z["P"], z["Q"]
    ours = cg(p, qq)[0]
    print(f"{kind}: pymanopt {ref:.12f} ({res.iterations} its), fm-jointdiag {rep['energy']:.12f} "
          f"({rep['iterations']} its), recomputed {ours:.12f}, rel {abs(ours - ref) / abs(ref):.2e}")
    # The saved P, Q are on the Stiefel manifold and give the reported energy.
    assert np.abs(p.T @ p - np.eye(k)).max() < 1e-10 and np.abs(qq.T @ qq - np.eye(k)).max() < 1e-10
    assert abs(ours - rep["energy"]) <= 1e-10 * abs(ref)
    if kind == "trace":
        assert rep["converged"]
        assert abs(ours - ref) <= 1e-6 * abs(ref), (ours, ref)
    else:
        assert ours <= ref * (1 + 1e-9), (ours, ref)
    # C12 = Q P^T.
    assert np.allclose(z["C12"], qq @ p.T, atol=1e-12)
