"""The AV2 converter on a tiny hand-written log (no shared data needed): file attributes,
progress, the reference lidar's calibration, and cuboid labels where boxes overlap."""

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather

from semanticflow_core.categories import INDEX
from semanticflow_core.data import open_scene
from semanticflow_core.data.av2 import _POSE_COLS, convert_av2, open_av2_log
from semanticflow_core.data.av2_labels import Cuboids, cuboid_flow_labels
from semanticflow_core.geometry import make_se3

T0, T1 = 100_000_000, 200_000_000
IDENTITY = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # qw qx qy qz tx ty tz


def _write(path, cols) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    feather.write_feather(pa.table(cols), path)


def _pose_cols(rows) -> dict:
    return {c: pa.array([r[k] for r in rows], pa.float64()) for k, c in enumerate(_POSE_COLS)}


def _tiny_log(root, annotations: bool = True):
    """Two sweeps of three points, identity ego poses, two lidars in the calibration (the
    reference one second), and one box at x = 10 that moves 1 m forward."""
    pts = {"x": [10.0, 20.0, 0.0], "y": [0.0, 5.0, 0.0], "z": [0.0, 0.0, 0.0]}
    for ts in (T0, T1):
        _write(
            root / "sensors" / "lidar" / f"{ts}.feather",
            {**{c: pa.array(v, pa.float32()) for c, v in pts.items()},
             "intensity": pa.array([1.0, 2.0, 3.0], pa.float32())},
        )  # fmt: skip
    _write(
        root / "city_SE3_egovehicle.feather",
        {"timestamp_ns": pa.array([T0, T1], pa.int64()), **_pose_cols([IDENTITY] * 2)},
    )
    _write(
        root / "calibration" / "egovehicle_SE3_sensor.feather",
        {
            "sensor_name": pa.array(["down_lidar", "up_lidar"]),
            **_pose_cols([(1.0, 0, 0, 0, 1.3, 0, 0.5), (1.0, 0, 0, 0, 1.3, 0, 1.6)]),
        },
    )
    if annotations:
        _write(
            root / "annotations.feather",
            {
                "timestamp_ns": pa.array([T0, T1], pa.int64()),
                "track_uuid": pa.array(["car", "car"]),
                "category": pa.array(["BUS", "BUS"]),
                "length_m": pa.array([4.0, 4.0]),
                "width_m": pa.array([2.0, 2.0]),
                "height_m": pa.array([2.0, 2.0]),
                **_pose_cols([(1.0, 0, 0, 0, 10.0, 0, 0), (1.0, 0, 0, 0, 11.0, 0, 0)]),
            },
        )
    return root


def test_converted_file_attributes_name_source_log_and_ground_truth(tmp_path):
    log = _tiny_log(tmp_path / "log-with-gt")
    assert convert_av2(log, tmp_path / "gt.h5") == 2
    with open_scene(tmp_path / "gt.h5") as s:
        assert s.attrs == {"source": "argoverse2", "log_id": "log-with-gt", "has_gt": True}
        f = s.frame(0)
        # the box moves 1 m forward, the ego stands still: only the point in it moves
        np.testing.assert_allclose(f.flow, [[1, 0, 0], [0, 0, 0], [0, 0, 0]], atol=1e-6)
        assert f.category.tolist() == [INDEX["BUS"], 0, 0] and f.instance_id.tolist() == [1, 0, 0]
    bare = _tiny_log(tmp_path / "bare", annotations=False)
    convert_av2(bare, tmp_path / "bare.h5")
    with open_scene(tmp_path / "bare.h5") as s:
        assert s.attrs == {"source": "argoverse2", "log_id": "bare", "has_gt": False}
        assert s.frame(0).flow is None


def test_progress_reports_frames_done_and_total(tmp_path):
    calls = []
    convert_av2(
        _tiny_log(tmp_path / "log"), tmp_path / "out.h5", progress=lambda *a: calls.append(a)
    )
    assert calls == [(1, 2), (2, 2)]


def test_sensor_pose_is_the_up_lidar_row_of_the_calibration(tmp_path):
    log = _tiny_log(tmp_path / "log")
    sensor = open_av2_log(log).sensor_pose
    np.testing.assert_allclose(sensor, make_se3(np.eye(3), np.array([1.3, 0.0, 1.6])))
    convert_av2(log, tmp_path / "out.h5")
    with open_scene(tmp_path / "out.h5") as s:
        np.testing.assert_allclose(s.frame(1).sensor_origin, [1.3, 0.0, 1.6])


def _box(x: float) -> np.ndarray:
    return make_se3(np.eye(3), np.array([x, 0.0, 0.0]))


def test_a_vanished_track_does_not_stop_the_boxes_after_it():
    # Box 1 (track 1) vanishes at t+1; box 2 (track 2), further along x, moves 2 m forward.
    c0 = Cuboids(
        np.array([1, 2], np.int32),
        ("BUS", "PEDESTRIAN"),
        np.array([[2.0, 2.0, 2.0], [2.0, 2.0, 2.0]]),
        np.stack([_box(0.0), _box(10.0)]),
    )
    c1 = Cuboids(
        np.array([2], np.int32), ("PEDESTRIAN",), np.array([[2.0, 2.0, 2.0]]), _box(12.0)[None]
    )
    pts = np.array([[0, 0, 0], [10, 0, 0], [30, 0, 0]], np.float32)
    lab = cuboid_flow_labels(pts, np.eye(4), c0, c1)
    assert lab.valid.tolist() == [False, True, True]
    assert lab.instance_id.tolist() == [1, 2, 0]
    assert lab.category.tolist() == [INDEX["BUS"], INDEX["PEDESTRIAN"], 0]
    np.testing.assert_allclose(lab.flow[1:], [[2, 0, 0], [0, 0, 0]], atol=1e-6)


def test_a_later_tracked_box_makes_an_overlapping_point_valid_again():
    # Box 1 (track 1, vanishes) and box 2 (track 2, moves 1 m) both hold x = 1; the later
    # box wins, so that point is valid with box 2's motion; x = -1 is in box 1 only.
    c0 = Cuboids(
        np.array([1, 2], np.int32),
        ("BUS", "BICYCLE"),
        np.array([[4.0, 2.0, 2.0], [4.0, 2.0, 2.0]]),
        np.stack([_box(0.0), _box(2.0)]),
    )
    c1 = Cuboids(
        np.array([2], np.int32), ("BICYCLE",), np.array([[4.0, 2.0, 2.0]]), _box(3.0)[None]
    )
    pts = np.array([[-1, 0, 0], [1, 0, 0]], np.float32)
    lab = cuboid_flow_labels(pts, np.eye(4), c0, c1)
    assert lab.valid.tolist() == [False, True]
    assert lab.instance_id.tolist() == [1, 2]
    np.testing.assert_allclose(lab.flow[1], [1, 0, 0], atol=1e-6)
