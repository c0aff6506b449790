"""Conventions checked against the data (data/conventions.py): each warning on its
known-answer case, none on the shared scenes or a default simulated one; and ``--poses
DIR``, one pose file per sweep."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from semanticflow_core.data import open_scene
from semanticflow_core.data.conventions import (
    ground_level,
    ground_warning,
    pose_warnings,
    scene_conventions,
)
from semanticflow_core.data.points import PointsConfig, convert_points
from semanticflow_core.errors import InputError
from semanticflow_core.geometry import inv_se3, make_se3, rot_zyx, transform_points
from tests.core.data.test_points import WORLD, H, _folder

STAMPS = np.arange(12) * 100_000_000  # 10 Hz


def _drive(steps) -> np.ndarray:
    """(K, 4, 4) poses of an ego moving ``steps[k]`` (x, y in its own frame) each sweep."""
    P = [np.eye(4)]
    for dx, dy in steps:
        P.append(P[-1] @ make_se3(np.eye(3), np.array([dx, dy, 0.0])))
    return np.array(P)


def test_a_2_hz_log_converted_at_10_hz_drives_45_m_s():
    """Keyframes 0.5 s apart of a car at 9 m/s, stamped 0.1 s apart."""
    lines = pose_warnings(STAMPS, _drive([(4.5, 0.0)] * 11))
    assert len(lines) == 1
    assert "the poses imply up to 45 m/s at the scene's 10 Hz" in lines[0]
    assert "frames 0, 1, 2, 3, 4, 5 and 5 more" in lines[0] and "--rate" in lines[0]
    assert pose_warnings(STAMPS * 5, _drive([(4.5, 0.0)] * 11)) == []  # at 2 Hz: 9 m/s


def test_a_dropped_sweep_is_a_jump_among_its_neighbours():
    steps = [(0.16, 0.0)] * 11
    steps[6] = (0.97, 0.0)  # the handheld log's gap
    (line,) = pose_warnings(STAMPS, _drive(steps))
    assert line.startswith("frame 6 to the next: a 0.97 m step where the neighbours move 0.16 m")
    assert pose_warnings(STAMPS, _drive([(0.16, 0.0)] * 11)) == []


@pytest.mark.parametrize(
    ("step", "way"), [((0.0, 1.0), "along its y axis"), ((-1.0, 0.0), "backwards (along −x)")]
)
def test_an_ego_that_does_not_drive_along_x(step, way):
    (line,) = pose_warnings(STAMPS, _drive([step] * 11))
    assert f"the ego moves mostly {way} in its own frame (0% of the moving steps" in line
    assert "--extrinsic" in line
    assert pose_warnings(STAMPS, _drive([(1.0, 0.1)] * 11)) == []  # forward, drifting


def test_the_ground_in_the_sensor_frame_names_the_sensor_height():
    assert ground_level(WORLD) == pytest.approx(0.0, abs=0.05)  # the street's ground
    below = WORLD - [0.0, 0.0, H]  # the sensor's frame, H above the ground
    line = ground_warning({0: ground_level(below), 5: ground_level(below)})
    assert line.startswith("the ground lies at z = -1.70 m (frames 0, 5)")
    assert line.endswith("give --sensor-height 1.70")
    assert ground_warning({0: ground_level(WORLD)}) is None


def test_convert_points_warns_of_a_y_forward_sensor_and_a_missing_height(tmp_path):
    """The whole route: sweeps of a sensor whose forward axis is y (x to the right),
    H above the ground, driving forward 1 m a sweep. Converted with neither --extrinsic
    nor --sensor-height it warns of both; with docs/data.md's worked extrinsic, of
    neither."""
    y_forward = make_se3(rot_zyx(-np.pi / 2, 0.0, 0.0), np.zeros(3))  # ego <- sensor axes
    poses = [make_se3(np.eye(3), np.array([1.0 * k, 0.0, H])) @ y_forward for k in range(4)]
    sweeps = [transform_points(inv_se3(P), WORLD) for P in poses]
    d = _folder(tmp_path, "bin", sweeps)
    pose_file = tmp_path / "poses.txt"
    pose_file.write_text("\n".join(" ".join(f"{v:.17g}" for v in P[:3].ravel()) for P in poses))

    def convert(out, extrinsic=None) -> list[str]:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            convert_points(d, out, poses=pose_file, extrinsic=extrinsic)
        return [str(w.message) for w in seen]

    text = convert(tmp_path / "s.h5")
    assert any("moves mostly along its y axis" in t and "--extrinsic" in t for t in text), text
    assert any("--sensor-height 1.70" in t for t in text), text
    extrinsic = tmp_path / "y_forward.txt"  # docs/data.md's, with this sensor's height
    extrinsic.write_text(f"0 1 0 0\n-1 0 0 0\n0 0 1 {H}\n0 0 0 1\n")
    assert convert(tmp_path / "t.h5", extrinsic) == []


def test_none_warns_on_a_default_simulated_scene(sim_scene):
    with open_scene(sim_scene) as scene:
        assert scene_conventions(scene) == []


def test_none_warns_on_the_shared_kitti_and_av2_scenes(kitti_seq, av2_log, tmp_path):
    from semanticflow_core.data.av2 import convert_av2
    from semanticflow_core.data.kitti import convert_kitti
    from tests.conftest import kitti_first_sweeps

    kitti, av2 = tmp_path / "k.h5", tmp_path / "a.h5"
    convert_kitti(kitti_first_sweeps(kitti_seq, tmp_path / "k", n=12), kitti)
    convert_av2(av2_log, av2)
    for path in (kitti, av2):
        with open_scene(path) as scene:
            assert scene_conventions(scene) == [], path


def _pose_folder(tmp_path, names, poses) -> object:
    d = tmp_path / "poses"
    d.mkdir()
    for name, P in zip(names, poses, strict=True):
        (d / name).write_text(" ".join(f"{v:.17g}" for v in P.ravel()) + "\n")  # 4 x 4
    return d


def test_a_folder_of_one_pose_file_per_sweep(tmp_path):
    """12 sweeps and 12 pose files named 1..12: natural order puts 2 before 10 (a shell's
    `cat *` would not); the scene's poses are those of the files, in sweep order."""
    poses = [make_se3(np.eye(3), np.array([1.0 * k, 0.0, 0.0])) for k in range(12)]
    sweeps = [transform_points(inv_se3(P), WORLD) for P in poses]
    d = _folder(tmp_path, "bin", sweeps)
    folder = _pose_folder(tmp_path, [f"pose_{k + 1}.txt" for k in range(12)], poses)
    out = tmp_path / "s.h5"
    convert_points(d, out, PointsConfig(frame="ego"), poses=folder)
    with open_scene(out) as scene:
        np.testing.assert_allclose(scene.poses(), np.array(poses), atol=1e-12)
    # one file short: both folders named, nothing written
    (folder / "pose_12.txt").unlink()
    with pytest.raises(InputError, match=r"11 pose files for 12 sweeps in .*sweeps") as e:
        convert_points(d, tmp_path / "t.h5", PointsConfig(frame="ego"), poses=folder)
    assert str(folder) in str(e.value) and not (tmp_path / "t.h5").exists()


def test_pose_files_named_as_the_sweeps_match_by_name(tmp_path):
    poses = [make_se3(np.eye(3), np.array([1.0 * k, 0.0, 0.0])) for k in range(3)]
    d = _folder(tmp_path, "bin", [transform_points(inv_se3(P), WORLD) for P in poses])
    # the sweeps are 000.bin, 001.bin, 002.bin; an extra file does not disturb the match
    folder = _pose_folder(tmp_path, ["002.txt", "000.txt", "001.txt", "extra.txt"],
                          [poses[2], poses[0], poses[1], np.eye(4)])  # fmt: skip
    convert_points(d, tmp_path / "s.h5", PointsConfig(frame="ego"), poses=folder)
    with open_scene(tmp_path / "s.h5") as scene:
        np.testing.assert_allclose(scene.poses(), np.array(poses), atol=1e-12)
