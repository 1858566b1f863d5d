"""Helpers shared by test_descriptors_pyfm.py and test_solve_pyfm.py (and scripts/bench_solve.py):
spectra computed once with pyFM and stored in the fm-eigs .npz layout, and pyFM objects built
from exactly those eigenpairs, so that both sides start from identical inputs."""
import functools
import pathlib
import tempfile

import numpy as np
import scipy.sparse as sp

_CACHE = pathlib.Path(tempfile.mkdtemp(prefix="fm_solve_test_"))


@functools.lru_cache(maxsize=None)
def pyfm_spectrum(mesh_path, k):
    """Compute k eigenpairs with pyFM (TriMesh.process) and save them as an fm-eigs spectrum:
    evals, evecs (n,k), mass (n,) = diagonal of pyFM's A, vertices, faces. Returns the path."""
    from pyFM.mesh import TriMesh

    mesh_path = str(mesh_path)
    m = TriMesh.load(mesh_path)
    m.process(k)
    # Name by parent folder and stem: faust_6890/tr_reg_000 and faust_r_5k/tr_reg_000 differ.
    pp = pathlib.Path(mesh_path)
    out = _CACHE / f"{pp.parent.name}_{pp.stem}_{k}.npz"
    np.savez(
        out,
        evals=m.eigenvalues,
        evecs=m.eigenvectors,
        mass=np.asarray(m.mass.diagonal()),
        vertices=m.vertices,
        faces=m.faces.astype(np.int64),
    )
    return str(out)


def pyfm_mesh(spec_path):
    """A pyFM TriMesh carrying exactly the eigenpairs and lumped mass of a spectrum file."""
    from pyFM.mesh import TriMesh

    z = np.load(spec_path)
    m = TriMesh(z["vertices"], z["faces"])
    m.eigenvalues = z["evals"].copy()
    m.eigenvectors = z["evecs"].copy()
    m.mass = sp.diags(z["mass"]).tocsc()
    return m
