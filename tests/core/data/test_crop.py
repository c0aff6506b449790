"""`crop_pair`: the square range is open at its edge, and each frame keeps its own points."""

import numpy as np

from semanticflow_core.data import Frame, FramePair
from semanticflow_core.data.crop import PairDatasetConfig, crop_pair


def test_range_crop_is_strict_on_both_axes_and_keeps_frames_apart():
    # frame 0: inside, on the x edge, on the y edge, beyond in -y; frame 1: other points
    f0 = Frame(np.array([[1, 1, 0], [5, 0, 0], [0, 5, 0], [0, -6, 0]], np.float32), 0)
    f1 = Frame(np.array([[2, -2, 1], [-5, 1, 0], [1, -5, 0]], np.float32), 100)
    em = np.eye(4)
    em[0, 3] = 0.5
    out = crop_pair(FramePair(f0, f1, em), PairDatasetConfig(range_m=5.0))
    np.testing.assert_array_equal(out.frame0.points, [[1, 1, 0]])
    np.testing.assert_array_equal(out.frame1.points, [[2, -2, 1]])
    assert out.frame0.timestamp_ns == 0 and out.frame1.timestamp_ns == 100
    np.testing.assert_array_equal(out.ego_motion, em)


def test_ground_removal_without_range_keeps_frame0_first():
    f0 = Frame(np.zeros((3, 3), np.float32), 0, ground_mask=np.array([True, False, False]))
    f1 = Frame(np.ones((2, 3), np.float32), 100, ground_mask=np.array([False, False]))
    out = crop_pair(FramePair(f0, f1), PairDatasetConfig(remove_ground=True))
    assert out.frame0.num_points == 2 and out.frame1.num_points == 2
    assert out.frame0.timestamp_ns == 0
    assert out.frame1 is f1  # nothing to drop: the frame itself
