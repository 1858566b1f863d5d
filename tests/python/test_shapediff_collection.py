"""fm-shapediff --collection on the FAUST 6890 registrations tr_reg_000..019 (two subjects, ten
poses each: 000-009 and 010-019), every shape against tr_reg_000 through the identity point map
(the registrations share their vertices) turned into C_0_j (60 x 20) by fm-p2p --to-fmap:
the two subjects are linearly separable in the 2-D PCA embedding of the conformal shape
differences (an LP feasibility problem: y_i (w . x_i + b) >= 1), and of the area ones; the
outputs have the documented shapes. Runs whenever ../shared/data is present."""
import json

import numpy as np
import pytest
from scipy.optimize import linprog

from conftest import SHARED, needs_shared, run, tool

F6 = SHARED / "faust_6890"


def separable(x, y):
    """Strict linear separability of the points x (N, d) by the labels y in {-1, 1}."""
    n, d = x.shape
    # Variables (w (d), b); constraints -y_i (w . x_i + b) <= -1.
    a = -y[:, None] * np.hstack([x, np.ones((n, 1))])
    r = linprog(np.zeros(d + 1), A_ub=a, b_ub=-np.ones(n), bounds=[(None, None)] * (d + 1))
    return r.status == 0


@needs_shared
def test_subjects_separate(tmp_path):
    shapes = [F6 / f"tr_reg_{i:03d}.off" for i in range(20)]
    maps = tmp_path / "maps"
    maps.mkdir()
    specs = []
    for i, m in enumerate(shapes):
        s = tmp_path / f"s{i:02d}.npz"
        run([tool("fm-eigs"), str(m), "-k", "60", "-o", str(s), "-q"])
        specs.append(s)
    ident = tmp_path / "id.npy"
    np.save(ident, np.arange(6890, dtype=np.int64))
    for j, s in enumerate(specs):
        run([tool("fm-p2p"), "--to-fmap", str(specs[0]), str(s), str(ident), "--k1", "20", "--k2", "60", "-o", str(maps / f"C_0_{j}.npy")])
    lst = tmp_path / "shapes.txt"
    lst.write_text("".join(f"{s.name}\n" for s in specs))
    out, emb = tmp_path / "sds.npz", tmp_path / "e.json"
    run([tool("fm-shapediff"), "--collection", str(lst), "--maps", str(maps), "--base", "0", "-o", str(out), "--embed-out", str(emb)])
    z = np.load(out)
    assert z["area"].shape == (20, 20, 20) and z["conformal"].shape == (20, 20, 20)
    assert z["pca_conformal"].shape == (20, 2) and z["dist_conformal"].shape == (20, 20)
    # The base against itself: D_A = I (identity map, same shape).
    assert np.abs(z["area"][0] - np.eye(20)).max() < 1e-8
    d = z["dist_conformal"]
    assert np.allclose(d, d.T) and np.all(np.diag(d) == 0)
    e = json.loads(emb.read_text())
    assert e["k"] == 20 and len(e["conformal"]["coords"]) == 20
    y = np.array([-1.0] * 10 + [1.0] * 10)
    assert separable(z["pca_conformal"], y), z["pca_conformal"]
    assert separable(z["pca_area"], y), z["pca_area"]
    # Same subject closer than the other subject on average (conformal distances to the base).
    assert d[0, 1:10].mean() < d[0, 10:].mean()
