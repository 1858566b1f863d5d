"""fm-descriptors against pyFM 1.3.1 (compute_spectral_descriptors) on identical eigenpairs."""
import numpy as np
import pytest

from conftest import DATA, run, tool
from pyfm_solve_common import pyfm_mesh, pyfm_spectrum

MESH = DATA / "faust_r" / "tr_reg_000.off"
pytestmark = pytest.mark.skipif(not MESH.exists(), reason="data/faust_r missing")


@pytest.fixture(scope="module")
def spec():
    return pyfm_spectrum(MESH, 130)


def ours(spec, tmp_path, *args):
    out = tmp_path / "d.npy"
    run([tool("fm-descriptors"), spec, "-o", str(out), *args])
    return np.load(out)


def pyfm(spec, **kw):
    from pyFM.functional import FunctionalMapping

    m = pyfm_mesh(spec)
    fm = FunctionalMapping(m, m)
    fm.compute_spectral_descriptors(**kw)
    return fm.descr1


def close(a, b, rtol=1e-8):
    assert a.shape == b.shape
    err = np.abs(a - b).max() / np.abs(b).max()
    assert err < rtol, err


CASES = [
    ([], dict()),  # pyFM defaults: WKS, 100 energies, 128 eigenpairs
    (["--kind", "hks"], dict(descr_type="HKS")),
    (["--kind", "wks", "--subsample-step", "2"], dict(subsample_step=2)),
    (["--kind", "hks", "-n", "20", "--k", "50", "--subsample-step", "3"],
     dict(descr_type="HKS", n_descr=20, k_descr=50, subsample_step=3)),
]


@pytest.mark.parametrize("args,kw", CASES)
def test_plain(spec, tmp_path, args, kw):
    close(ours(spec, tmp_path, *args), pyfm(spec, **kw))


@pytest.mark.parametrize("kind", ["hks", "wks"])
@pytest.mark.parametrize("only", [False, True])
def test_landmarks(spec, tmp_path, kind, only):
    lm = np.array([10, 500, 2500, 4000, 4998])
    f = tmp_path / "lm.txt"
    np.savetxt(f, lm, fmt="%d")
    args = ["--kind", kind, "-n", "30", "--landmarks", str(f)] + (["--landmarks-only"] if only else [])
    close(ours(spec, tmp_path, *args),
          pyfm(spec, descr_type=kind.upper(), n_descr=30, landmarks=lm, landmarks_only=only))


def test_segments(spec, tmp_path):
    n = np.load(spec)["mass"].shape[0]
    lab = np.arange(n) % 3 - 1  # labels -1 (none), 0, 1
    f = tmp_path / "seg.txt"
    np.savetxt(f, lab, fmt="%d")
    d = ours(spec, tmp_path, "--kind", "none", "--segments", str(f))
    mass = np.load(spec)["mass"]
    assert d.shape == (n, 2)
    for j, l in enumerate([0, 1]):
        ind = (lab == l).astype(float)
        ref = ind / np.sqrt(mass @ ind)
        close(d[:, j], ref, 1e-12)
