"""Edges of the scene reader and writer that mutation testing found unchecked: reading
some keys only, dropping invalid points frame by frame, and what gets compressed."""

import warnings

import h5py
import numpy as np
import pytest

from semanticflow_core.data import SceneWriter, open_scene
from tests.conftest import toy_frame


def _scene(path, bad):
    """Three frames of 20 points with flow; frame k has NaN in the rows ``bad[k]``."""
    with SceneWriter(path) as w:
        for k in range(3):
            w.add(toy_frame(k * 100_000_000, n=20, seed=k))
    with h5py.File(path, "r+") as f:  # the writer refuses NaN points: put them in after
        for k in range(3):
            lidar = f[str(k * 100_000_000)]["lidar"]
            for r in bad[k]:
                lidar[r] = np.nan
    return path


def test_only_reads_the_named_keys_besides_the_points(tmp_path):
    s = open_scene(_scene(tmp_path / "s.h5", [[], [], []]))
    f = s.frame(1, only=("flow",))
    assert f.flow is not None and f.pose is None and f.flow_valid is None
    assert s.frame(1).pose is not None  # every key by default


def test_invalid_points_are_dropped_per_frame_with_one_warning(tmp_path):
    path = _scene(tmp_path / "s.h5", [[2], [0, 5], []])
    with pytest.warns(UserWarning) as rec:
        s = open_scene(path, drop_invalid=True)
    (w,) = rec
    assert "dropped 3 invalid points" in str(w.message)
    assert "1 in frame 0 (t=0), 2 in frame 1 (t=100000000)" in str(w.message)
    with h5py.File(path) as f:
        lidar = [f[k]["lidar"][:] for k in sorted(f, key=int)]
    assert np.array_equal(s.frame(0).points, np.delete(lidar[0], [2], axis=0))
    assert np.array_equal(s.frame(1).points, np.delete(lidar[1], [0, 5], axis=0))
    assert np.array_equal(s.frame(-1).points, lidar[2])  # negative: from the end
    assert [s.num_points(k) for k in range(3)] == [19, 18, 20]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a clean scene opens without a word
        open_scene(_scene(tmp_path / "clean.h5", [[], [], []]), drop_invalid=True)


def test_arrays_of_more_than_16_rows_are_compressed(tmp_path):
    with SceneWriter(tmp_path / "a.h5") as w:
        w.add(toy_frame(0, n=17))
        w.add(toy_frame(1, n=16))
    with SceneWriter(tmp_path / "b.h5", compression=None) as w:
        w.add(toy_frame(0, n=17))
    with h5py.File(tmp_path / "a.h5") as f, h5py.File(tmp_path / "b.h5") as g:
        assert f["0"]["lidar"].compression == "gzip" and f["0"]["lidar"].shuffle
        assert f["1"]["lidar"].compression is None
        assert g["0"]["lidar"].compression is None


def test_a_scene_pickles_for_worker_processes(tmp_path):
    import pickle

    s = open_scene(_scene(tmp_path / "s.h5", [[], [], []]))
    f = s.frame(1)
    again = pickle.loads(pickle.dumps(s))
    assert np.array_equal(again.frame(1).points, f.points) and len(again) == 3


def test_frame_messages_and_masks_without_labels():
    from semanticflow_core.data.frame import Frame
    from semanticflow_core.data.scene_range import parse_frames
    from semanticflow_core.errors import InputError

    f = Frame(np.array([[0.0, 0, 0], [np.nan, 0, 0]], np.float32), 0)
    with pytest.raises(InputError) as e:
        f.validate("src")
    assert str(e.value).endswith("1 points have NaN or Inf coordinates")
    m = Frame(np.zeros((3, 3), np.float32), 0).valid_flow_mask()
    assert m.dtype == bool and not m.any()
    with pytest.raises(InputError, match=r"^--frames: 'x' is not a frame range"):
        parse_frames("x", 5)
