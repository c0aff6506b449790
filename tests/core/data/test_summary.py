"""`summarize` and its ground-truth statistics on scenes whose every count is known."""

import numpy as np
import pytest

from semanticflow_core.categories import AV2_CATEGORIES
from semanticflow_core.data import Frame, SceneWriter, open_scene
from semanticflow_core.data.summary import summarize
from tests.conftest import write_toy_scene

DT = 100_000_000  # 10 Hz: the dynamic threshold is 0.05 m


def _frame(ts, flow_x, valid, category, instance, n=None):
    n = len(flow_x) if n is None else n
    flow = np.zeros((n, 3), np.float32)
    flow[:, 0] = flow_x
    return Frame(
        points=np.arange(3 * n, dtype=np.float32).reshape(n, 3),
        timestamp_ns=ts,
        pose=np.eye(4),
        flow=flow,
        flow_valid=np.array(valid, bool),
        category=np.array(category, np.uint8),
        instance_id=np.array(instance, np.int32),
    )


@pytest.fixture
def hand_scene(tmp_path):
    """Three frames 0.1 s apart, the ego standing still (identity ego motion).

    Frame 0: BS (static background), BD (background moving 0.1 m), FS (inst 5), FD (inst 6,
    0.2 m: 2 m/s), an invalid foreground point (inst 7, 0.5 m: not counted as moving) and
    an invalid background point. Frame 1: BS, FD (inst 8, 0.1 m), FS (inst 5 again).
    Frame 2 (last) carries no flow.
    """
    f0 = _frame(
        0,
        [0.0, 0.1, 0.0, 0.2, 0.5, 0.0],
        [1, 1, 1, 1, 0, 0],
        [0, 0, 1, 1, 2, 0],
        [0, 0, 5, 6, 7, 0],
    )
    f1 = _frame(DT, [0.0, 0.1, 0.0], [1, 1, 1], [0, 1, 2], [0, 8, 5])
    f2 = Frame(np.ones((3, 3), np.float32), 2 * DT, pose=np.eye(4))
    path = tmp_path / "hand.h5"
    with SceneWriter(path, attrs={"source": "by-hand"}) as w:
        w.add(f0, ego_motion=np.eye(4))
        w.add(f1, ego_motion=np.eye(4))
        w.add(f2)
    return path


def test_gt_statistics_by_hand(hand_scene):
    with open_scene(hand_scene) as s:
        gt = summarize(s).gt
    assert gt.pairs == 2
    assert gt.points == 9 and gt.valid == 7
    assert gt.background_static == 2
    assert gt.background_dynamic == 1
    assert gt.foreground_static == 2
    assert gt.foreground_dynamic == 2
    assert gt.instances == 4  # 5, 6, 7, 8
    assert gt.dynamic_instances == 2  # 6, 8
    # foreground points of every validity; category 1 is ANIMAL, 2 ARTICULATED_BUS
    assert gt.category_points == {AV2_CATEGORIES[0]: 3, AV2_CATEGORIES[1]: 2}
    assert gt.max_speed_mps == pytest.approx(2.0, rel=1e-5)  # 0.2 m in 0.1 s


def test_scene_sizes_by_hand(hand_scene):
    with open_scene(hand_scene) as s:
        summary = summarize(s, read_frames=False)
    assert summary.frames == 3
    assert summary.points_min == 3 and summary.points_max == 6
    assert summary.points_mean == pytest.approx(4.0)  # (6 + 3 + 3) / 3
    assert summary.duration_s == pytest.approx(0.2)
    assert summary.has_poses and not summary.has_ground and not summary.has_sensor_pose
    assert summary.source == "by-hand" and summary.gt is None


def test_a_static_scene_has_zero_speed_and_only_background_static(tmp_path):
    # toy frames: 100 points, zero flow, all valid, no categories; three frames = two pairs
    with open_scene(write_toy_scene(tmp_path / "toy.h5", frames=3)) as s:
        gt = summarize(s).gt
    assert gt.pairs == 2 and gt.points == 200 and gt.valid == 200
    assert gt.background_static == 200
    assert gt.foreground_static == gt.foreground_dynamic == gt.background_dynamic == 0
    assert gt.instances == 0 and gt.category_points == {}
    assert gt.max_speed_mps == 0.0
