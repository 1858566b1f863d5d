"""fm-laplace's mesh readers against trimesh / plyfile on the same PLY and OBJ files, and its
.npz against pyFM's cotangent_weights / dia_area_mat / fem_area_mat on a real mesh.

The vertices and faces fm-laplace read are the `vertices` / `faces` arrays of its .npz.
"""
import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from plyfile import PlyData, PlyElement
from pyFM.mesh import file_utils
from pyFM.mesh.laplacian import cotangent_weights, dia_area_mat, fem_area_mat

from conftest import DATA, SHARED, needs_shared, run, tool

MESH0 = DATA / "faust_r" / "tr_reg_000.off"


def laplace(path, *args, warnings=b""):
    """Run fm-laplace on `path` and return the loaded npz."""
    out = path.parent / (path.name + ".npz")
    r = run([tool("fm-laplace"), str(path), *args, "-o", str(out)])
    assert r.stderr == warnings, r.stderr
    return np.load(out)


def dedupe(f):
    """Faces without later copies of the same vertex set (fm-laplace's clean-up)."""
    seen, keep = set(), []
    for i, t in enumerate(f):
        k = tuple(sorted(t))
        if k not in seen and len(set(t)) == 3:
            seen.add(k)
            keep.append(i)
    return f[keep]


@pytest.fixture(scope="module")
def faust():
    v, f = file_utils.read_off(str(MESH0))
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)


def write_ply(path, v, f, byte_order, text=False):
    """float32 coordinates between extra properties; faces as a uchar/uint list."""
    vt = [("quality", "f8"), ("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")]
    va = np.zeros(len(v), dtype=vt)
    for k, c in zip("xyz", v.T):
        va[k] = c
    va["quality"] = np.arange(len(v))
    va["red"] = 200
    fa = np.empty(len(f), dtype=[("vertex_indices", "i4", (3,))])
    fa["vertex_indices"] = f
    els = [
        PlyElement.describe(va, "vertex"),
        PlyElement.describe(fa, "face", len_types={"vertex_indices": "u1"}, val_types={"vertex_indices": "u4"}),
    ]
    PlyData(els, text=text, byte_order=byte_order).write(str(path))


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_ply_matches_plyfile(tmp, faust, fmt):
    v, f = faust
    p = tmp / f"m_{fmt}.ply"
    write_ply(p, v, f, byte_order=">" if fmt == "binary_big_endian" else "<", text=fmt == "ascii")
    ref = PlyData.read(str(p))
    assert ref.text == (fmt == "ascii")
    rv = np.stack([ref["vertex"][k] for k in "xyz"], axis=1).astype(np.float64)
    rf = np.stack(ref["face"]["vertex_indices"]).astype(np.int64)
    z = laplace(p)
    assert z["vertices"].shape == rv.shape and z["faces"].shape == rf.shape
    np.testing.assert_array_equal(z["vertices"], rv)  # float32 widened exactly
    np.testing.assert_array_equal(z["faces"], rf)
    # trimesh agrees too (same vertex order with process=False).
    tm = trimesh.load(str(p), process=False)
    np.testing.assert_array_equal(z["vertices"], np.asarray(tm.vertices))
    np.testing.assert_array_equal(z["faces"], np.asarray(tm.faces))


def test_obj_matches_trimesh(tmp, faust):
    v, f = faust
    m = trimesh.Trimesh(v, f, process=False)
    p = tmp / "m.obj"
    # With normals: faces are written as `f a//a b//b c//c`.
    p.write_text(trimesh.exchange.obj.export_obj(m, include_normals=True))
    assert "//" in p.read_text()
    tm = trimesh.load(str(p), process=False, maintain_order=True)
    z = laplace(p)
    np.testing.assert_array_equal(z["vertices"], np.asarray(tm.vertices))
    np.testing.assert_array_equal(z["faces"], np.asarray(tm.faces))
    # pyFM's own OBJ reader keeps the file order as well.
    pv, pf = file_utils.read_obj(str(p))[:2]
    np.testing.assert_array_equal(z["vertices"], pv)
    np.testing.assert_array_equal(z["faces"], pf)


def test_off_matches_pyfm_reader(faust, tmp):
    v, f = faust
    z = laplace(_copy(MESH0, tmp))
    np.testing.assert_array_equal(z["vertices"], v)
    np.testing.assert_array_equal(z["faces"], f)


def _copy(src, tmp):
    dst = tmp / src.name
    dst.write_bytes(src.read_bytes())
    return dst


def rel(a, b):
    a, b = sp.csc_matrix(a), sp.csc_matrix(b)
    return sp.linalg.norm(a - b) / sp.linalg.norm(b)


def test_npz_reconstructs_pyfm_matrices(tmp, faust):
    v, f = faust
    p = _copy(MESH0, tmp)
    z = laplace(p)
    # The three lines of the docs:
    W = sp.csc_matrix((z["W_data"], z["W_indices"], z["W_indptr"]), shape=tuple(z["W_shape"]))
    M = sp.diags(z["M"])
    assert z["W_indices"].dtype == np.int64 and z["W_indptr"].dtype == np.int64
    W_ref = cotangent_weights(v, f)
    M_ref = dia_area_mat(v, f)
    assert W.shape == W_ref.shape == (4999, 4999)
    assert rel(W, W_ref) < 1e-12
    assert np.max(np.abs(W - W_ref)) <= 1e-12 * np.max(np.abs(W_ref))
    assert rel(M, M_ref) < 1e-12
    np.testing.assert_allclose(z["M"], M_ref.diagonal(), rtol=1e-12)
    # Same sparsity pattern: every stored entry is an edge or a diagonal.
    assert (W != 0).sum() == (W_ref != 0).sum()
    # Full (FEM) mass.
    zf = laplace(p, "--mass", "full")
    Mf = sp.csc_matrix((zf["M_data"], zf["M_indices"], zf["M_indptr"]), shape=tuple(zf["M_shape"]))
    assert rel(Mf, fem_area_mat(v, f)) < 1e-12
    # Voronoi: sums to the area like the others.
    zv = laplace(p, "--mass", "voronoi")
    assert abs(zv["M"].sum() - M_ref.sum()) < 1e-12 * M_ref.sum()


def test_ply_quads_fan_triangulated_like_trimesh(tmp):
    # A 3 x 2 grid of unit quads.
    nx, ny = 4, 3
    v = np.array([[i, j, 0.0] for j in range(ny) for i in range(nx)])
    quads = [[j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i] for j in range(ny - 1) for i in range(nx - 1)]
    va = np.array([tuple(p) for p in v], dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    fa = np.empty(len(quads), dtype=[("vertex_indices", object)])
    fa["vertex_indices"] = [np.array(q, dtype=np.int32) for q in quads]
    p = tmp / "quads.ply"
    PlyData([PlyElement.describe(va, "vertex"), PlyElement.describe(fa, "face")], text=False).write(str(p))
    z = laplace(p)
    tm = trimesh.load(str(p), process=False)
    np.testing.assert_array_equal(z["vertices"], np.asarray(tm.vertices))
    # Same diagonal (a, c) of each quad (a, b, c, d): we write (a,b,c),(a,c,d), trimesh
    # (a,b,c),(c,d,a) and lists all first triangles first. Compare as sets of oriented
    # triangles, each rotated to start at its smallest index.
    def canon(t):
        k = int(np.argmin(t))
        return tuple(int(x) for x in np.roll(t, -k))

    ours = sorted(map(canon, z["faces"]))
    theirs = sorted(map(canon, np.asarray(tm.faces)))
    assert ours == theirs
    np.testing.assert_array_equal(z["faces"][:2], [quads[0][:3], [quads[0][0], quads[0][2], quads[0][3]]])
    assert abs(z["M"].sum() - 6.0) < 1e-14


@needs_shared
@pytest.mark.parametrize(
    "rel_path",
    [
        "pyfm-examples/camel_gallop/camel-gallop-03.off",  # CRLF line ends
        "pyfm-examples/lion-00.off",  # indented vertex lines
        "tosca_r_5k_isometric/cat0.off",
        "shrec16_partial_dpfm_example/shapes/",  # first .off in the folder (a partial shape)
    ],
)
def test_shared_off_files_match_trimesh_and_pyfm(tmp, rel_path):
    p = SHARED / rel_path
    if rel_path.endswith("/"):
        p = sorted(p.glob("*.off"))[0]
    q = _copy(p, tmp)
    v, f = file_utils.read_off(str(p))
    # SHREC'16 cuts-cat has 12 faces doubled with the opposite orientation: removed, with a warning.
    nd = len(f) - len(dedupe(f))
    w = b"" if nd == 0 else (
        f"fm-laplace: warning: {q}: removed {nd} duplicate face(s) "
        "(same vertices as an earlier face; the first is kept)\n").encode()
    z = laplace(q, warnings=w)
    tm = trimesh.load(str(p), process=False)
    np.testing.assert_array_equal(z["vertices"], np.asarray(tm.vertices))
    np.testing.assert_array_equal(z["faces"], dedupe(np.asarray(tm.faces)))
    np.testing.assert_array_equal(z["vertices"], v)
    np.testing.assert_array_equal(z["faces"], dedupe(f))
    # With the duplicates removed on the pyFM side too, the matrices agree.
    assert rel(sp.csc_matrix((z["W_data"], z["W_indices"], z["W_indptr"]), shape=tuple(z["W_shape"])),
               cotangent_weights(v, dedupe(f))) < 1e-12
    np.testing.assert_allclose(z["M"], dia_area_mat(v, dedupe(f)).diagonal(), rtol=1e-12)
