"""``--drop-invalid``: a scene with NaN, Inf and corrupt points inserted among its points
gives, on the valid rows, exactly what the scene without them gives, and every per-point
output keeps a row per point of the file, the dropped ones marked invalid.

The known answer is the clean scene: the dirty one is the clean one with five rows
inserted (three in frame 0, two in frame 2), so dropping them must give its labels,
predictions and scores to the bit.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from semanticflow_core.data import Scene
from semanticflow_core.data.validity import VALID_KEY, expand, valid_points
from tests.workbench.test_cli import _one_line_error, run

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints" / "tiny.pt"
# frame index -> (row, xyz) inserted, in the order the rows end up in the dirty file
INSERTED = {
    0: [(5, (np.nan, 1.0, 2.0)), (100, (np.inf, 0.0, 0.0)), (1000, (1e30, 3.0, 0.0))],
    2: [(7, (np.nan, np.nan, np.nan)), (2000, (0.0, -np.inf, 1.0))],
}


def _dirty_copy(clean: Path, out: Path) -> dict[int, np.ndarray]:
    """``clean`` with the rows of INSERTED added to every per-point dataset (junk values
    beside the bad points); returns frame -> (N,) bool, True at the clean rows."""
    masks = {}
    with h5py.File(clean, "r") as src, h5py.File(out, "w") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        for i, key in enumerate(sorted(src.keys(), key=int)):
            g, n = src[key], src[key]["lidar"].shape[0]
            rows = INSERTED.get(i, [])
            keep = np.ones(n + len(rows), bool)
            keep[[r for r, _ in rows]] = False
            masks[i] = keep
            h = dst.create_group(key)
            for name, ds in g.items():
                a = ds[()]
                if a.ndim >= 1 and a.shape[0] == n:
                    full = np.zeros((len(keep),) + a.shape[1:], a.dtype)
                    full[keep] = a
                    if name == "lidar" and rows:
                        full[~keep] = [xyz for _, xyz in rows]
                    a = full
                h.create_dataset(name, data=a)
    return masks


@pytest.fixture(scope="module")
def scenes(tmp_path_factory, sim_scene):
    d = tmp_path_factory.mktemp("drop")
    clean = d / "clean.h5"
    clean.write_bytes(Path(sim_scene).read_bytes())
    masks = _dirty_copy(clean, d / "dirty.h5")
    return clean, d / "dirty.h5", masks


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_valid_points_and_expand_known_answers():
    pts = np.array([[0, 0, 0], [np.nan, 0, 0], [1e5, 0, 0], [0, 1e5 + 1, 0], [0, 0, -np.inf]])
    assert valid_points(pts.astype(np.float64)).tolist() == [True, False, True, False, False]
    valid = np.array([True, False, True])
    assert expand(np.array([7, 9]), valid, 0).tolist() == [7, 0, 9]
    rows = expand(np.ones((2, 3), np.float32), valid, np.array([4, 5, 6], np.float32))
    assert rows.tolist() == [[1, 1, 1], [4, 5, 6], [1, 1, 1]]
    assert expand(np.array([1, 2]), None, 0).tolist() == [1, 2]


def test_a_scene_read_with_drop_invalid_is_the_clean_scene(scenes):
    clean, dirty, masks = scenes
    with Scene(clean) as c, Scene(dirty, drop_invalid=True) as d:
        assert d.dropped() == {0: (d.timestamps[0], 3), 2: (d.timestamps[2], 2)}
        for i in range(len(c)):
            fc, fd = c.frame(i), d.frame(i)
            assert fd.num_points == fc.num_points == d.num_points(i)
            assert d.file_points(i) == fc.num_points + len(INSERTED.get(i, []))
            np.testing.assert_array_equal(fd.points, fc.points)
            np.testing.assert_array_equal(fd.flow, fc.flow)
            np.testing.assert_array_equal(fd.instance_id, fc.instance_id)
            v = d.point_valid(i)
            assert (v is None) == (i not in INSERTED)
            if v is not None:
                np.testing.assert_array_equal(v, masks[i])


def test_without_the_flag_the_scene_is_refused_and_the_line_names_the_flag(scenes, tmp_path):
    _, dirty, _ = scenes
    before = _digest(dirty)
    out = tmp_path / "x.labels.h5"
    res = run("label", dirty, "--out", out)
    _one_line_error(res, "dirty.h5 [frame 0", "points have NaN or Inf", "--drop-invalid")
    assert not out.exists() and _digest(dirty) == before


def _warning_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("semanticflow: warning:")]


def test_label_rows_line_up_with_the_file_points(scenes, tmp_path):
    clean, dirty, masks = scenes
    before = _digest(dirty)
    res_c = run("label", clean, "--out", tmp_path / "c.labels.h5")
    res_d = run("label", dirty, "--out", tmp_path / "d.labels.h5", "--drop-invalid")
    assert res_c.returncode == 0 and res_d.returncode == 0, res_d.stderr
    (line,) = _warning_lines(res_d.stderr)  # one line for the whole scene
    assert "dirty.h5: dropped 5 invalid points" in line
    assert "3 in frame 0 (t=" in line and "2 in frame 2 (t=" in line
    assert _digest(dirty) == before
    with h5py.File(tmp_path / "c.labels.h5") as fc, h5py.File(tmp_path / "d.labels.h5") as fd:
        for i, key in enumerate(sorted(fc.keys(), key=int)):
            keep = masks[i]
            assert (VALID_KEY in fd[key]) == (i in INSERTED)
            if i in INSERTED:
                np.testing.assert_array_equal(fd[key][VALID_KEY][()], keep)
            for name in ("dufo", "cluster", "cluster_raw", "ground"):
                d = fd[key][name][()]
                assert len(d) == len(keep)
                np.testing.assert_array_equal(d[keep], fc[key][name][()])
                assert not d[~keep].any()  # ψ 0, no cluster, not ground
            if "ego_motion" in fc[key]:  # the same points, so the same ICP, bit for bit
                em_d, em_c = fd[key]["ego_motion"][()], fc[key]["ego_motion"][()]
                assert em_d.tobytes() == em_c.tobytes()
    # the sidecar reads back for the kept points only, in the scene's order
    from semanticflow_core.coarse.labels_file import open_labels

    with Scene(dirty, drop_invalid=True) as d:
        lab = open_labels(tmp_path / "d.labels.h5", d).frame(0, d.num_points(0))
        with h5py.File(tmp_path / "c.labels.h5") as fc:
            np.testing.assert_array_equal(lab.cluster, fc[str(d.timestamps[0])]["cluster"][()])


@pytest.mark.skipif(not CKPT.is_file(), reason="checkpoints/tiny.pt is not in this checkout")
def test_infer_and_eval_line_up_with_the_original_points(scenes, tmp_path):
    clean, dirty, masks = scenes
    pc, pd = tmp_path / "c.pred.h5", tmp_path / "d.pred.h5"
    assert run("infer", clean, "--checkpoint", CKPT, "--out", pc).returncode == 0
    res = run("infer", dirty, "--checkpoint", CKPT, "--out", pd, "--drop-invalid")
    assert res.returncode == 0, res.stderr
    assert len(_warning_lines(res.stderr)) == 1
    with h5py.File(pc) as fc, h5py.File(pd) as fd:
        assert sorted(fc.keys()) == sorted(fd.keys())
        for i, key in enumerate(sorted(fc.keys(), key=int)):
            keep = masks[i]
            for name in ("flow", "label", "label_score", "instance", "instance_score"):
                d, c = fd[key][name][()], fc[key][name][()]
                assert len(d) == len(keep), name
                np.testing.assert_allclose(d[keep], c, atol=1e-6, err_msg=name)
            if i in INSERTED:
                np.testing.assert_array_equal(fd[key][VALID_KEY][()], keep)
                # dropped points: the ego flow of the sensor origin, label 0, no instance
                origin = fd[key]["ego_motion"][()][:3, 3].astype(np.float32)
                np.testing.assert_array_equal(fd[key]["flow"][()][~keep], [origin] * (~keep).sum())
                assert not fd[key]["label"][()][~keep].any()
                assert not fd[key]["instance"][()][~keep].any()
    jc, jd = tmp_path / "c.json", tmp_path / "d.json"
    assert run("eval", pc, "--gt", clean, "--json", jc).returncode == 0
    res = run("eval", pd, "--gt", dirty, "--json", jd, "--drop-invalid")
    assert res.returncode == 0, res.stderr
    c, d = json.loads(jc.read_text()), json.loads(jd.read_text())
    assert c["flow"] == d["flow"] and c["seg"] == d["seg"]
    # without the flag the predictions' scene is refused, with the flag named
    _one_line_error(run("eval", pd, "--gt", dirty), "--drop-invalid")


def test_info_counts_the_kept_points(scenes):
    clean, dirty, _ = scenes
    rc, rd = run("info", clean), run("info", dirty, "--drop-invalid")
    assert rc.returncode == 0 and rd.returncode == 0, rd.stderr
    body = lambda out: [ln for ln in out.splitlines() if not ln.startswith("scene")]  # noqa: E731
    assert body(rc.stdout) == body(rd.stdout)  # same points, same ground truth
    assert len(_warning_lines(rd.stderr)) == 1


def test_a_frame_with_only_invalid_points_is_one_line(tmp_path, sim_scene):
    bad = tmp_path / "allnan.h5"
    bad.write_bytes(Path(sim_scene).read_bytes())
    with h5py.File(bad, "r+") as f:
        first = sorted(f.keys(), key=int)[1]
        f[first]["lidar"][...] = np.nan
    _one_line_error(run("info", bad, "--drop-invalid"), "[frame 1", "every point is invalid")


def test_a_point_valid_mask_of_the_wrong_length_is_one_line(scenes, tmp_path):
    clean, _, _ = scenes
    pred = tmp_path / "p.h5"
    with Scene(clean) as s, h5py.File(pred, "w") as f:
        for i in range(s.num_pairs):
            n = s.num_points(i)
            g = f.create_group(str(s.timestamps[i]))
            g["flow"] = np.zeros((n, 3), np.float32)
            g["label"] = np.zeros(n, np.int32)
            g[VALID_KEY] = np.ones(n + 1, bool)
    _one_line_error(run("eval", pred, "--gt", clean), "p.h5", VALID_KEY, "rows")


def test_the_viewer_shows_the_kept_points_with_their_labels(scenes, tmp_path):
    from semanticflow_core.coarse.labels_file import open_labels
    from workbench.viewer import ViewerApp

    clean, dirty, _ = scenes
    side = tmp_path / "d.labels.h5"
    assert run("label", dirty, "--out", side, "--drop-invalid").returncode == 0
    with Scene(clean) as c, Scene(dirty, drop_invalid=True) as d:
        labels = open_labels(side, d)
        with ViewerApp(d, labels=labels, frame=0, context=0, port=0) as app:
            np.testing.assert_array_equal(app.handles["pc0"].points, c.frame(0).points)
            assert len(app.state.labels.cluster) == c.num_points(0)
