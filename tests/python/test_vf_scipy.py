"""fm-vf against SciPy's expm and pyFM's orientation operator (Ren et al. 2018), on a real mesh.

D_V of the rotated gradient field n x grad f is pyFM's `get_orientation_op(grad f, ...)` in the
reduced basis (Phi^T A Op Phi, A the lumped mass, whose inverse inside Op cancels); the flow's
functional map is scipy.linalg.expm(T D_V).
"""
import numpy as np
import pytest
import scipy.linalg

from conftest import DATA, SHARED, run, tool


def real_mesh():
    for p in (SHARED / "faust_r_5k" / "tr_reg_000.off", DATA / "faust_r" / "tr_reg_000.off"):
        if p.exists():
            return p
    pytest.skip("no real mesh (../shared/data or data/faust_r)")


@pytest.fixture(scope="module")
def spec(tmp_path_factory):
    d = tmp_path_factory.mktemp("vf")
    s = d / "s.npz"
    run([tool("fm-eigs"), str(real_mesh()), "-k", "40", "-q", "-o", str(s)])
    return d, s, np.load(s)


def test_flow_against_scipy_expm(spec):
    d, s, z = spec
    v = z["vertices"]
    f = v[:, 1] * v[:, 0] + v[:, 2]
    np.save(d / "f.npy", f)
    for src, T in ((["--rotate-axis", "0.2,1,-0.3"], 2.7), (["--rot-grad", str(d / "f.npy")], -1.3),
                   (["--grad", str(d / "f.npy")], 0.4)):
        run([tool("fm-vf"), str(s), *src, "-k", "30", "-o", str(d / "dv.npy"), "--flow", str(T),
             "--fmap-out", str(d / "c.npy")])
        D, C = np.load(d / "dv.npy"), np.load(d / "c.npy")
        ref = scipy.linalg.expm(T * D)
        err = np.abs(C - ref).max() / np.abs(ref).max()
        print(f"expm {src[0]}: relative max error {err:.1e}")
        assert err < 1e-12, (src, err)


def test_rot_grad_is_pyfm_orientation_op(spec):
    from pyFM.mesh.geometry import get_orientation_op, grad_f

    d, s, z = spec
    v, fc, mass, phi = z["vertices"], z["faces"], z["mass"], z["evecs"][:, :30]
    f = np.sin(3 * v[:, 0]) + v[:, 1] * v[:, 2]
    np.save(d / "f.npy", f)
    run([tool("fm-vf"), str(s), "--rot-grad", str(d / "f.npy"), "-k", "30", "-o", str(d / "dv.npy")])
    D = np.load(d / "dv.npy")
    n = np.cross(v[fc[:, 1]] - v[fc[:, 0]], v[fc[:, 2]] - v[fc[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    op = get_orientation_op(grad_f(f, v, fc, n), v, fc, n, mass)
    ref = phi.T @ (mass[:, None] * (op @ phi))
    err = np.abs(D - ref).max() / np.abs(ref).max()
    print(f"pyFM orientation op: relative max error {err:.1e}")
    assert err < 1e-10, err
