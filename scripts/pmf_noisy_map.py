"""A noisy initial point map for PMF tests and benchmarks: the nearest-neighbour map of a pyFM
functional map fitted on WKS descriptors (no refinement), between two meshes.

    python scripts/pmf_noisy_map.py MESH1 MESH2 OUT_P21.npy [--k 20]

P21[i] = vertex of MESH1 matched to vertex i of MESH2 (pyFM's p2p_21 convention).
"""
import argparse
import sys

import numpy as np


def noisy_map(mesh1, mesh2, k=20, k_process=60, n_descr=50):
    from pyFM.mesh import TriMesh
    from pyFM.functional import FunctionalMapping

    m1 = TriMesh.load(mesh1, area_normalize=True, center=False)
    m2 = TriMesh.load(mesh2, area_normalize=True, center=False)
    fm = FunctionalMapping(m1, m2)
    fm.preprocess(n_descr=n_descr, descr_type="WKS", k_process=k_process, k_descr=k_process)
    fm.fit(K=(k, k), w_descr=1e0, w_lap=1e-2, w_dcomm=1e-1, w_orient=0, optinit="zeros")
    return np.asarray(fm.get_p2p(), dtype=np.int64)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("mesh1")
    ap.add_argument("mesh2")
    ap.add_argument("out")
    ap.add_argument("--k", type=int, default=20)
    a = ap.parse_args()
    p = noisy_map(a.mesh1, a.mesh2, k=a.k)
    np.save(a.out, p)
    print(f"{a.out}: {p.shape[0]} entries, {len(np.unique(p))} distinct", file=sys.stderr)


if __name__ == "__main__":
    main()
