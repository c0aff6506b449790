"""Which ground-truth objects count as moving, on a pair built by hand."""

import numpy as np

from semanticflow_core.data.frame import Frame, FramePair
from semanticflow_core.eval.objects import dynamic_objects
from semanticflow_core.geometry import rot_zyx


def _pair(dt_s=0.1):
    """Five objects of 10 points and 10 background points; the ego yaws 3° and drives
    1 m. Object 1 is a pedestrian walking 0.14 m a frame (1.4 m/s at 10 Hz); objects 2
    and 3 have 4 and 5 of their 10 points moving; object 4 moves but its flow is not
    valid; object 5 stands still."""
    ego = np.eye(4)
    ego[:3, :3], ego[:3, 3] = rot_zyx(0.05, 0.0, 0.0), [1.0, 0.0, 0.0]
    ids = np.repeat(np.arange(6), 10).astype(np.int32)  # 0 = background
    pts = np.random.default_rng(1).uniform(-10, 10, (60, 3)).astype(np.float32)
    ego_flow = pts @ ego[:3, :3].T + ego[:3, 3] - pts
    walk = np.zeros(60, bool)
    walk[10:20] = True  # the pedestrian
    walk[20:24] = True  # 4 of object 2's points
    walk[30:35] = True  # 5 of object 3's points
    walk[40:50] = True  # object 4
    flow = (ego_flow + walk[:, None] * [0.14, 0.0, 0.0]).astype(np.float32)
    valid = ids != 4
    f0 = Frame(pts, 0, flow=flow, flow_valid=valid, instance_id=ids)
    f1 = Frame(pts + flow, int(dt_s * 1e9))
    return FramePair(f0, f1, ego)


def test_moving_means_half_the_points_above_half_a_metre_a_second():
    got = dynamic_objects(_pair())
    expected = np.where(
        np.isin(np.repeat(np.arange(6), 10), [1, 3]), np.repeat(np.arange(6), 10), 0
    )
    np.testing.assert_array_equal(got, expected)


def test_the_speed_threshold_follows_the_frame_rate():
    """At 2 Hz, 0.14 m a frame is 0.28 m/s: nothing moves."""
    assert not dynamic_objects(_pair(dt_s=0.5)).any()
