"""Invalid points: `expand`, the drop warning, and a scene read with ``drop_invalid``."""

import h5py
import numpy as np
import pytest

from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.data.checks import scalar
from semanticflow_core.data.validity import drop_message, expand
from semanticflow_core.errors import InputError
from tests.conftest import toy_frame


def test_expand_puts_values_at_valid_rows_and_fill_elsewhere():
    values = np.array([[1.0, 2.0], [3.0, 4.0]], np.float32)
    out = expand(values, np.array([True, False, True]), -1.0)
    np.testing.assert_array_equal(out, [[1, 2], [-1, -1], [3, 4]])
    assert out.dtype == np.float32
    np.testing.assert_array_equal(
        expand(np.array([7, 8]), np.array([False, True, True]), 0), [0, 7, 8]
    )
    assert expand(values, None, 0.0) is values


def test_drop_message_lists_frames_in_order():
    msg = drop_message({2: (200, 5), 0: (100, 1)}, "s.h5")
    assert msg == (
        "s.h5: dropped 6 invalid points (NaN, Inf or beyond 100000 m): "
        "1 in frame 0 (t=100), 5 in frame 2 (t=200)"
    )


def test_drop_invalid_scene_counts_only_valid_points(tmp_path):
    dirty = toy_frame(10, 20, seed=1)
    pts = dirty.points.copy()
    pts[[3, 7], 0] = np.nan
    pts[11, 2] = 2e5  # beyond 1e5 m
    path = tmp_path / "dirty.h5"
    with SceneWriter(path) as w:
        w.add(toy_frame(0, 20, seed=0))
        w.add_group(10, {"lidar": pts})
    with pytest.warns(UserWarning, match=r"dropped 3 invalid points .*: 3 in frame 1 \(t=10\)"):
        s = open_scene(path, drop_invalid=True)
    with s:
        assert s.num_points(1) == 17 and s.num_points(0) == 20 and s.file_points(1) == 20
        assert s.point_valid(0) is None
        assert np.flatnonzero(~s.point_valid(1)).tolist() == [3, 7, 11]
        np.testing.assert_array_equal(s.frame(1).points, np.delete(pts, [3, 7, 11], axis=0))


def test_unreadable_points_name_the_lidar_key(tmp_path):
    path = tmp_path / "text.h5"
    with h5py.File(path, "w") as f:
        f.create_group("5").create_dataset("lidar", data=np.array([[b"a", b"b", b"c"]]))
    with pytest.raises(InputError, match=r"text.h5 \[frame 0, t=5\]: cannot read 'lidar'"):
        open_scene(path, drop_invalid=True)


def test_scalar_names_its_key():
    assert scalar("here", "dt", np.float32(0.5)) == 0.5
    with pytest.raises(InputError, match="cannot read 'dt'"):
        scalar("here", "dt", "soon")
    with pytest.raises(InputError, match=r"'dt' must be a number, got shape \(2,\)"):
        scalar("here", "dt", [1.0, 2.0])
