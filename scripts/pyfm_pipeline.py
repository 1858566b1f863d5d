#!/usr/bin/env python3
"""The reference pipeline through pyFM (pyfmaps 1.3.1), with the same parameters as ours, timed per
stage: laplace (mesh loading + cotan operators), eigs, wks, solve, zoomout, p2p.

Shape 1 = MESH1, shape 2 = MESH2; the output is pyFM's p2p_21 (for each vertex of shape 2 a vertex
of shape 1), evaluated afterwards by our fm-eval, so both pipelines are measured identically.

Parameters (matching `make demo` / `make bench`): K_EIGS eigenpairs on each shape, N_DESCR WKS
descriptors from K_EIGS eigenpairs (l2-normalised, pyFM's default), fit at K_SOLVE with pyFM's
default weights, ZoomOut from K_SOLVE to K_FINAL with step 1, p2p from the final map.

BLAS threads are what the environment says (run it once with OPENBLAS_NUM_THREADS=1
OMP_NUM_THREADS=1 and once without; the benchmark quotes the faster).

Usage: pyfm_pipeline.py MESH1 MESH2 --p2p P21.npy --times T.json [--k-eigs 100] [--n-descr 100]
       [--k-solve 50] [--k-final 100] [--w-orient 0]
"""
import argparse
import json
import os
import sys
import time
import warnings

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mesh1")
    ap.add_argument("mesh2")
    ap.add_argument("--p2p", required=True, help="output p2p_21 (.npy, int64)")
    ap.add_argument("--times", required=True, help="output per-stage times (.json)")
    ap.add_argument("--k-eigs", type=int, default=100)
    ap.add_argument("--n-descr", type=int, default=100)
    ap.add_argument("--k-solve", type=int, default=50)
    ap.add_argument("--k-final", type=int, default=100)
    ap.add_argument("--w-orient", type=float, default=0.0, help="fit's orientation weight (pyFM default 0)")
    a = ap.parse_args()
    if not (0 < a.k_solve <= a.k_final <= a.k_eigs):
        sys.exit("pyfm_pipeline.py: need 0 < k-solve <= k-final <= k-eigs")

    # Imports outside the timed stages (also the lazily imported solvers, so no stage pays for them).
    import scipy.sparse.linalg  # noqa: F401
    import scipy.spatial  # noqa: F401
    from pyFM.functional import FunctionalMapping
    from pyFM.mesh import TriMesh
    from pyFM.mesh import laplacian as pyfm_lap

    warnings.simplefilter("ignore", DeprecationWarning)
    times = {}

    def stage(name, f):
        t = time.perf_counter()
        r = f()
        times[name] = times.get(name, 0.0) + time.perf_counter() - t
        return r

    def load_ops():
        m1 = TriMesh.load(a.mesh1)
        m2 = TriMesh.load(a.mesh2)
        m1.compute_operators()
        m2.compute_operators()
        return m1, m2

    m1, m2 = stage("laplace", load_ops)

    def eigs():
        for m in (m1, m2):
            m.eigenvalues, m.eigenvectors = pyfm_lap.laplacian_spectrum(m.stiffness, m.mass, spectrum_size=a.k_eigs)

    stage("eigs", eigs)
    model = FunctionalMapping(m1, m2)
    stage("wks", lambda: model.compute_spectral_descriptors(n_descr=a.n_descr, descr_type="WKS", k_descr=a.k_eigs))
    stage("solve", lambda: model.fit(K=(a.k_solve, a.k_solve), w_orient=a.w_orient))
    fm = model.FM_12
    if a.k_final > a.k_solve:
        fm = stage("zoomout", lambda: model.zoomout_refine(fm, nit=a.k_final - a.k_solve, step=1))
    else:
        times["zoomout"] = 0.0
    p2p = stage("p2p", lambda: model.get_p2p(fm))
    np.save(a.p2p, np.asarray(p2p, dtype=np.int64))
    blas = "pinned" if os.environ.get("OPENBLAS_NUM_THREADS") == "1" else "unpinned"
    times["total"] = sum(times.values())
    out = {
        "tool": "pyFM",
        "blas": blas,
        "mesh1": a.mesh1,
        "mesh2": a.mesh2,
        "params": {"k_eigs": a.k_eigs, "n_descr": a.n_descr, "k_solve": a.k_solve, "k_final": a.k_final, "w_orient": a.w_orient},
        "times": times,
    }
    with open(a.times, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
