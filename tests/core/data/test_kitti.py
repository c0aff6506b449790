"""KITTI odometry: the shared sequence converts with LiDAR poses that align its sweeps
(the data README's 0.07-0.15 m), an ego frame on the ground, and clean errors."""

import shutil

import numpy as np
import pytest
from scipy.spatial import cKDTree

from semanticflow_core.data import open_scene
from semanticflow_core.data.kitti import DEFAULT_DT_NS, convert_kitti
from semanticflow_core.errors import InputError
from semanticflow_core.geometry import inv_se3, make_se3, rot_zyx, transform_points


def test_converted_sequence_is_aligned_by_its_poses(kitti_seq, tmp_path):
    out = tmp_path / "kitti.h5"
    assert convert_kitti(kitti_seq, out) == 30
    s = open_scene(out)
    assert s.attrs["source"] == "kitti-odometry" and not s.attrs["has_gt"]
    assert set(np.diff(s.timestamps)) == {DEFAULT_DT_NS}
    f0 = s.frame(0)
    # The car accelerates along the LiDAR's x (forward): about 0.67 m in the first sweep,
    # 0.95 m in the last (the data README), the same heading throughout.
    first, last = s.pair(0).ego_motion[:3, 3], s.pair(28).ego_motion[:3, 3]
    assert 0.62 < -first[0] < 0.72 and 0.9 < -last[0] < 1.0
    for step in (first, last):
        assert abs(step[1]) < 0.05 and abs(step[2]) < 0.05
    # The ego frame stands on the ground: the road under the car is near z = 0.
    near = np.linalg.norm(f0.points[:, :2], axis=1) < 8
    assert abs(np.percentile(f0.points[near, 2], 5)) < 0.25
    # Structure above the road, moved into frame 0 by the poses, lands on frame 0's:
    # the next sweep within 0.1 m (0.2 m unaligned), the fifth within 0.2 m (0.52 m).
    tree = cKDTree(f0.points)
    for i, most in ((1, 0.1), (5, 0.2)):
        f = s.frame(i)
        up = f.points[:, 2] > 0.5
        to0 = np.linalg.inv(f0.pose) @ f.pose
        d_posed = np.median(tree.query(transform_points(to0, f.points[up]))[0])
        d_raw = np.median(tree.query(f.points[up])[0])
        assert d_posed < most and 2 * d_posed < d_raw


def test_bad_kitti_folders(kitti_seq, tmp_path):
    seq = tmp_path / "sequences" / "00"
    shutil.copytree(kitti_seq / "velodyne", seq / "velodyne")
    with pytest.raises(InputError, match="no calib.txt"):
        convert_kitti(seq, tmp_path / "a.h5")
    shutil.copy(kitti_seq / "calib.txt", seq / "calib.txt")
    (tmp_path / "poses").mkdir()
    poses = (kitti_seq.parent.parent / "poses" / "00.txt").read_text().splitlines()
    (tmp_path / "poses" / "00.txt").write_text("\n".join(poses[:4]) + "\n")
    with pytest.raises(InputError, match="4 poses for sweeps up to frame 29"):
        convert_kitti(seq, tmp_path / "b.h5")
    (tmp_path / "poses" / "00.txt").write_text("\n".join(poses) + "\n")
    last = sorted((seq / "velodyne").glob("*.bin"))[-1]
    last.write_bytes(last.read_bytes()[:-6])
    with pytest.raises(InputError, match="not a whole number of 16-byte points"):
        convert_kitti(seq, tmp_path / "c.h5")
    assert not any(tmp_path.glob("*.h5"))  # nothing half-written


def _synthetic_sequence(root):
    """A two-sweep KITTI layout that needs no shared data: sequences/00 and poses/00.txt."""
    seq = root / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(2):
        pts = np.hstack([rng.uniform(-20, 20, (50, 3)), rng.uniform(0, 1, (50, 1))])
        (seq / "velodyne" / f"{i:06d}.bin").write_bytes(pts.astype(np.float32).tobytes())
    eye = " ".join(map(str, np.eye(4)[:3].ravel()))
    (seq / "calib.txt").write_text(f"P0: {eye}\nTr: {eye}\n")
    (root / "poses").mkdir()
    (root / "poses" / "00.txt").write_text(f"{eye}\n{eye}\n")
    return seq


def test_a_synthetic_sequence_converts_and_its_broken_parts_are_one_error(tmp_path):
    seq = _synthetic_sequence(tmp_path / "k")
    assert convert_kitti(seq, tmp_path / "ok.h5") == 2
    with open_scene(tmp_path / "ok.h5") as s:
        assert len(s) == 2 and s.timestamps == [0, DEFAULT_DT_NS]
    (seq / "times.txt").write_text("0.0\nabc\n")
    with pytest.raises(InputError, match=r"times.txt: not one number \(seconds\) per line"):
        convert_kitti(seq, tmp_path / "a.h5")
    (seq / "times.txt").unlink()
    calib = (seq / "calib.txt").read_text()
    (seq / "calib.txt").write_text(calib.replace("Tr: 1.0", "Tr: nan"))
    with pytest.raises(InputError, match="calib.txt: holds NaN or Inf"):
        convert_kitti(seq, tmp_path / "b.h5")
    (seq / "calib.txt").write_text(calib)
    (seq / "velodyne" / "000001.bin").write_bytes(b"")
    with pytest.raises(InputError, match=r"000001.bin: an empty sweep"):
        convert_kitti(seq, tmp_path / "c.h5")
    assert sorted(p.name for p in tmp_path.glob("*.h5")) == ["ok.h5"]  # nothing half-written


def test_a_stretch_of_the_sequence_converts_alone(kitti_seq, tmp_path):
    # the held-out part of the shared sequence: sweeps 20-29, their own poses and times
    assert convert_kitti(kitti_seq, tmp_path / "val.h5", frames="20:30") == 10
    with open_scene(tmp_path / "val.h5") as s:
        assert s.timestamps[0] == 20 * DEFAULT_DT_NS and len(s) == 10
        step = s.pair(8).ego_motion[:3, 3]  # frames 28 -> 29: the car is at its fastest
        assert 0.9 < -step[0] < 1.0
    with pytest.raises(InputError, match="reaches beyond the 30-frame scene"):
        convert_kitti(kitti_seq, tmp_path / "bad.h5", frames="20:40")
    assert not (tmp_path / "bad.h5").exists()


def test_poses_are_conjugated_by_a_real_velodyne_to_camera_transform(tmp_path):
    """KITTI's poses are of cam0, so the LiDAR's motion is Tr⁻¹ · P · Tr. A static world
    seen by a LiDAR that moves as a non-trivial Tr says: the converted ego motion carries
    sweep 0's points exactly onto sweep 1's (same points, same order)."""
    seq = tmp_path / "k" / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    # Velodyne -> cam0: x_cam = -y_velo, y_cam = -z_velo, z_cam = x_velo, then a lever arm
    Tr = make_se3(rot_zyx(0.0, 0.01, 0.02) @ np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0.0]]),
                  np.array([0.03, -0.08, -0.27]))  # fmt: skip
    cam = [np.eye(4), make_se3(rot_zyx(0.0, 0.05, 0.0), np.array([0.1, 0.0, 0.95]))]
    world = np.random.default_rng(0).uniform(-20, 20, (200, 3))  # in the LiDAR's frame 0
    for i, P in enumerate(cam):
        lidar = inv_se3(Tr) @ P @ Tr
        pts = transform_points(inv_se3(lidar), world)
        (seq / "velodyne" / f"{i:06d}.bin").write_bytes(
            np.c_[pts, np.full(200, 0.5)].astype(np.float32).tobytes()
        )
    (seq / "calib.txt").write_text("Tr: " + " ".join(map(str, Tr[:3].ravel())) + "\n")
    (tmp_path / "k" / "poses").mkdir()
    rows = "".join(" ".join(map(str, P[:3].ravel())) + "\n" for P in cam)
    (tmp_path / "k" / "poses" / "00.txt").write_text(rows)
    assert convert_kitti(seq, tmp_path / "s.h5") == 2
    with open_scene(tmp_path / "s.h5") as s:
        pair = s.pair(0)
        moved = pair.frame0.points + pair.ego_flow()
        np.testing.assert_allclose(moved, pair.frame1.points, atol=1e-4)
        # about 0.95 m forward: cam0's z is the Velodyne's x
        assert inv_se3(pair.ego_motion)[0, 3] == pytest.approx(0.95, abs=0.02)


def test_times_with_nan_are_refused_and_progress_counts_sweeps(tmp_path):
    seq = _synthetic_sequence(tmp_path / "k")
    seen = []
    assert convert_kitti(seq, tmp_path / "ok.h5", progress=lambda d, n: seen.append((d, n))) == 2
    assert seen == [(1, 2), (2, 2)]
    (seq / "times.txt").write_text("0.0\nnan\n")
    with pytest.raises(InputError, match="times.txt"):
        convert_kitti(seq, tmp_path / "a.h5")
    assert not (tmp_path / "a.h5").exists()
