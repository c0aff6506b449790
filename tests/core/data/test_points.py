"""``convert points``: a known sequence written in every sweep format and every pose
format reads back to the same scene; the frame conventions, the ego box, the interval
warning and each bad input's one-line error."""

from __future__ import annotations

import struct
import warnings

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from semanticflow_core.data import open_scene
from semanticflow_core.data.points import (
    PointsConfig,
    convert_points,
    list_sweeps,
    natural_key,
    read_sweep,
)
from semanticflow_core.data.poses import read_pose_file, read_timestamps
from semanticflow_core.errors import InputError
from semanticflow_core.geometry import inv_se3, make_se3, rot_zyx, transform_points

H = 1.7  # the sensor's height above the ground
N = 300
TUM_T0 = "1700000000.05"  # TUM's first time, seconds; frames 0.1 s apart
TUM_NS = [1_700_000_000_050_000_000 + k * 100_000_000 for k in range(3)]


def _world():
    """(N, 3) world points and (N,) intensity: static, within 30 m, half of them on the
    ground at z = 0 (as a street is), half above it."""
    rng = np.random.default_rng(7)
    z = np.where(np.arange(N) % 2 == 0, 0.0, rng.uniform(0.3, 4.0, N))
    w = np.c_[rng.uniform(-30, 30, (N, 2)), z]
    return w, rng.uniform(0, 255, N).astype(np.float32).round(2)


def _poses():
    """world <- sensor of 3 frames: 1 m steps forward, a yaw, a small pitch and roll."""
    out = []
    for k in range(3):
        R = rot_zyx(0.05 * k, 0.02 * (-1) ** k, -0.01 * k)
        out.append(make_se3(R, np.array([1.0 * k, 0.1 * k, H + 0.01 * k])))
    return out


WORLD, INTENSITY = _world()
POSES = _poses()
#: the sweeps in the sensor frame: the world seen from each pose
SENSOR_PTS = [transform_points(inv_se3(P), WORLD) for P in POSES]


# -- writers of each format (our own, so the reader is checked against the format) -------
def _pcd_header(n, binary):
    return (
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\n"
        f"COUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
        f"DATA {'binary' if binary else 'ascii'}\n"
    )


def write_sweep(path, pts, inten):
    pts = np.asarray(pts, np.float32)
    a = np.c_[pts, inten].astype(np.float32)
    ext = path.suffix
    if ext == ".pcd" and "binary" in path.stem:
        path.write_bytes(_pcd_header(len(a), True).encode() + a.tobytes())
    elif ext == ".pcd":
        rows = "".join(" ".join(f"{v:.9g}" for v in r) + "\n" for r in a)
        path.write_text(_pcd_header(len(a), False) + rows)
    elif ext == ".ply":
        head = (
            "ply\nformat binary_little_endian 1.0\n"
            f"element vertex {len(a)}\nproperty float x\nproperty float y\n"
            "property float z\nproperty float intensity\nend_header\n"
        )
        path.write_bytes(head.encode() + a.astype("<f4").tobytes())
    elif ext == ".npy":
        np.save(path, a)
    elif ext == ".npz":
        np.savez(path, x=a[:, 0], y=a[:, 1], z=a[:, 2], intensity=a[:, 3])
    elif ext == ".bin":
        path.write_bytes(a.tobytes())
    else:
        raise ValueError(ext)


def write_poses(path, poses, fmt):
    lines = []
    for k, P in enumerate(poses):
        if fmt == "kitti":
            lines.append(" ".join(f"{v:.17g}" for v in P[:3].ravel()))
        elif fmt == "4x4":
            lines.append(" ".join(f"{v:.17g}" for v in P.ravel()))
        else:  # TUM: timestamp tx ty tz qx qy qz qw
            q = Rotation.from_matrix(P[:3, :3]).as_quat()
            t = f"1700000000.{5 + 10 * k:02d}"  # .05 .15 .25
            lines.append(" ".join([t, *(f"{v:.17g}" for v in (*P[:3, 3], *q))]))
    path.write_text("# a comment line\n" + "\n".join(lines) + "\n")
    return path


SWEEP_KINDS = ["ascii.pcd", "binary.pcd", "ply", "npy", "npz", "bin"]


def _folder(tmp_path, kind, sweeps=SENSOR_PTS, names=None):
    d = tmp_path / "sweeps"
    d.mkdir()
    for k, pts in enumerate(sweeps):
        name = (names[k] if names else f"{k:03d}") + ("_" + kind if "." in kind else "." + kind)
        write_sweep(d / name, pts, INTENSITY)
    return d


@pytest.mark.parametrize("pose_fmt", ["kitti", "4x4", "tum"])
@pytest.mark.parametrize("kind", SWEEP_KINDS)
def test_every_format_reads_back_to_the_same_scene(tmp_path, kind, pose_fmt):
    d = _folder(tmp_path, kind)
    poses = write_poses(tmp_path / "poses.txt", POSES, pose_fmt)
    rep = convert_points(d, tmp_path / "s.h5", PointsConfig(sensor_height_m=H), poses=poses)
    assert rep.frames == 3 and rep.points == 3 * N and rep.pose_format == pose_fmt
    lift = make_se3(np.eye(3), np.array([0, 0, H]))
    with open_scene(tmp_path / "s.h5") as s:
        assert s.attrs["source"] == "points" and not s.attrs["has_gt"]
        want_ts = TUM_NS if pose_fmt == "tum" else [0, 100_000_000, 200_000_000]
        assert s.timestamps == want_ts
        for k, f in enumerate(s.frames()):
            # the ego frame is the sensor's moved down onto the ground
            np.testing.assert_allclose(f.points, SENSOR_PTS[k] + [0, 0, H], atol=2e-6)
            np.testing.assert_array_equal(f.intensity, INTENSITY)
            np.testing.assert_allclose(f.sensor_pose, lift, atol=1e-12)
            np.testing.assert_allclose(f.pose, POSES[k] @ inv_se3(lift), atol=1e-9)
            # the known answer of it all: the pose carries the points back onto the world
            np.testing.assert_allclose(transform_points(f.pose, f.points), WORLD, atol=1e-4)
            # the ego origin is H below the sensor along the sensor's own z axis
            np.testing.assert_allclose(f.pose[:3, 3], (POSES[k] @ [0, 0, -H, 1])[:3], atol=1e-9)


def test_without_poses_the_scene_has_none(tmp_path):
    d = _folder(tmp_path, "npy")
    rep = convert_points(d, tmp_path / "s.h5", PointsConfig(rate_hz=20.0))
    assert rep.pose_format is None and rep.timestamps_from == "rate"
    with h5py.File(tmp_path / "s.h5") as f:
        groups = sorted(f, key=int)
        assert groups == ["0", "50000000", "100000000"]
        assert all("pose" not in f[g] and "sensor_pose" in f[g] for g in groups)
    with open_scene(tmp_path / "s.h5") as s:
        f = s.frame(1)
        assert f.pose is None
        np.testing.assert_array_equal(f.points, SENSOR_PTS[1])  # no height: the sensor's frame
        np.testing.assert_array_equal(f.sensor_pose, np.eye(4))


def test_ego_frame_sweeps_give_the_same_scene_as_sensor_frame_ones(tmp_path):
    """The same sequence written in the ego frame (poses world <- ego) with --frame ego."""
    lift = make_se3(np.eye(3), np.array([0, 0, H]))
    ego_poses = [P @ inv_se3(lift) for P in POSES]
    ego_pts = [transform_points(inv_se3(E), WORLD) for E in ego_poses]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    sens = _folder(tmp_path / "a", "bin")
    ego = _folder(tmp_path / "b", "bin", sweeps=ego_pts)
    cfg = PointsConfig(sensor_height_m=H)
    p_s = write_poses(tmp_path / "ps.txt", POSES, "4x4")
    p_e = write_poses(tmp_path / "pe.txt", ego_poses, "4x4")
    convert_points(sens, tmp_path / "s.h5", cfg, poses=p_s)
    convert_points(ego, tmp_path / "e.h5", PointsConfig(sensor_height_m=H, frame="ego"), poses=p_e)
    with open_scene(tmp_path / "s.h5") as s, open_scene(tmp_path / "e.h5") as e:
        for k in range(3):
            fs, fe = s.frame(k), e.frame(k)
            np.testing.assert_array_equal(fe.points, ego_pts[k])  # taken as they are
            np.testing.assert_allclose(fs.points, fe.points, atol=1e-5)
            np.testing.assert_allclose(fs.pose, fe.pose, atol=1e-9)
            np.testing.assert_array_equal(fs.sensor_pose, fe.sensor_pose)
    # taken as sensor-frame sweeps, the ego-frame ones would sit H too high
    convert_points(ego, tmp_path / "wrong.h5", cfg, poses=p_e)
    with open_scene(tmp_path / "wrong.h5") as w:
        assert np.abs(w.frame(0).points - ego_pts[0] - [0, 0, H]).max() < 1e-5


def test_an_extrinsic_rotates_and_lifts_the_sensor(tmp_path):
    # a sensor mounted yawed 90° (its x is the car's y), 0.5 m forward, 1.9 m up
    X = make_se3(rot_zyx(np.pi / 2, 0.0, 0.0), np.array([0.5, 0.0, 1.9]))
    ext = tmp_path / "ext.txt"
    ext.write_text("\n".join(" ".join(f"{v:.17g}" for v in r) for r in X) + "\n")
    d = _folder(tmp_path, "npz")
    rep = convert_points(d, tmp_path / "s.h5", extrinsic=ext)
    np.testing.assert_allclose(rep.sensor_pose, X, atol=1e-12)
    with open_scene(tmp_path / "s.h5") as s:
        f = s.frame(0)
        # the sensor's point (1, 0, 0) is the car's (0.5, 1, 1.9)
        np.testing.assert_allclose(f.points, transform_points(X, SENSOR_PTS[0]), atol=1e-5)
        np.testing.assert_allclose(f.points[:, 1] - 0.0, SENSOR_PTS[0][:, 0], atol=1e-4)
        np.testing.assert_allclose(f.points[:, 0] - 0.5, -SENSOR_PTS[0][:, 1], atol=1e-4)
    with pytest.raises(InputError, match="--extrinsic or --sensor-height, not both"):
        convert_points(d, tmp_path / "t.h5", PointsConfig(sensor_height_m=1.0), extrinsic=ext)
    ext.write_text("1 0 0 0\n0 2 0 0\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(InputError, match="ext.txt: the matrix is not a rigid transform"):
        convert_points(d, tmp_path / "t.h5", extrinsic=ext)


def test_the_ego_box_drops_exactly_the_points_inside(tmp_path):
    rng = np.random.default_rng(3)
    pts = rng.uniform(-4, 4, (N, 3)).astype(np.float32)
    pts[:3] = [[2.0, 0.0, 0.5], [-1.0, 1.0, -0.3], [0.0, 0.0, 5.0]]  # edges and a high one
    box = (-1.0, 2.0, -0.5, 1.0)  # in the ego frame: the sensor sits 1.5 m up
    inside = (pts[:, 0] >= -1) & (pts[:, 0] <= 2) & (pts[:, 1] >= -0.5) & (pts[:, 1] <= 1)
    assert inside[:3].all() and 10 < inside.sum() < 50
    d = _folder(tmp_path, "npy", sweeps=[pts, pts])
    cfg = PointsConfig(sensor_height_m=1.5, ego_box=box)
    rep = convert_points(d, tmp_path / "s.h5", cfg)
    assert rep.box_dropped == 2 * int(inside.sum())
    assert rep.points == 2 * int((~inside).sum())
    with open_scene(tmp_path / "s.h5") as s:
        assert s.attrs["box_dropped"] == rep.box_dropped
        f = s.frame(1)
        np.testing.assert_allclose(f.points, pts[~inside] + [0, 0, 1.5], atol=1e-6)
        np.testing.assert_array_equal(f.intensity, INTENSITY[~inside])
    d2 = tmp_path / "all_in"
    d2.mkdir()
    write_sweep(d2 / "0.npy", np.zeros((5, 3)), np.ones(5))
    with pytest.raises(InputError, match=r"0.npy: every point lies inside --ego-box"):
        convert_points(d2, tmp_path / "t.h5", cfg)
    for bad in ((2.0, 1.0, -1.0, 1.0), (0.0, 1.0, 1.0, 1.0), (0.0, np.inf, 0.0, 1.0)):
        with pytest.raises(InputError, match="--ego-box: must be finite with XMIN < XMAX"):
            PointsConfig(ego_box=bad)


def test_the_interval_warning_at_2_hz_and_none_at_10_hz(tmp_path):
    d = _folder(tmp_path, "bin")
    with pytest.warns(UserWarning, match=r"median sweep interval is 0.5 s \(2 Hz\)"):
        convert_points(d, tmp_path / "a.h5", PointsConfig(rate_hz=2.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rep = convert_points(d, tmp_path / "b.h5", PointsConfig(rate_hz=10.0, sensor_height_m=H))
        assert rep.median_interval_s == pytest.approx(0.1)
    ts = tmp_path / "t.txt"  # a timestamps file 0.3 s apart warns too
    ts.write_text("0.0\n0.3\n0.6\n")
    with pytest.warns(UserWarning, match="far from 0.1 s"):
        convert_points(d, tmp_path / "c.h5", timestamps=ts)


def test_timestamp_files_in_seconds_and_nanoseconds(tmp_path):
    d = _folder(tmp_path, "npy")
    ts = tmp_path / "t.txt"
    ts.write_text("1700000000.123456789\n1700000000.223456789\n1700000000.323456789\n")
    rep = convert_points(d, tmp_path / "a.h5", timestamps=ts)
    assert rep.timestamps_from == "file"
    want = [1_700_000_000_123_456_789 + k * 100_000_000 for k in range(3)]
    assert open_scene(tmp_path / "a.h5").timestamps == want  # exact, no float rounding
    ts.write_text("".join(f"{v}\n" for v in want))
    with pytest.raises(InputError, match="nanoseconds\\? give --timestamp-unit ns"):
        convert_points(d, tmp_path / "b.h5", timestamps=ts)
    convert_points(d, tmp_path / "b.h5", PointsConfig(timestamp_unit="ns"), timestamps=ts)
    assert open_scene(tmp_path / "b.h5").timestamps == want
    # --timestamps wins over TUM's
    poses = write_poses(tmp_path / "p.txt", POSES, "tum")
    cfg = PointsConfig(timestamp_unit="ns")
    convert_points(d, tmp_path / "c.h5", cfg, poses=poses, timestamps=ts)
    assert open_scene(tmp_path / "c.h5").timestamps == want
    assert read_timestamps(ts, "ns").dtype == np.int64


def test_sweeps_sort_by_the_numbers_in_their_names(tmp_path):
    assert sorted(["s10", "s2", "s1"], key=natural_key) == ["s1", "s2", "s10"]
    # written out of order: scan_2 holds frame 1, scan_10 frame 2
    d = _folder(tmp_path, "npy", names=["scan_1", "scan_2", "scan_10"])
    (d / "notes.txt").write_text("not a sweep")  # other files are left alone
    assert [p.name for p in list_sweeps(d)] == ["scan_1.npy", "scan_2.npy", "scan_10.npy"]
    convert_points(d, tmp_path / "s.h5")
    with open_scene(tmp_path / "s.h5") as s:
        np.testing.assert_array_equal(s.frame(2).points, SENSOR_PTS[2])


def test_npy_columns_and_npz_points_arrays(tmp_path):
    a = np.c_[np.arange(10), SENSOR_PTS[0][:10], INTENSITY[:10]].astype(np.float32)  # t,x,y,z,i
    np.save(tmp_path / "five.npy", a)
    with pytest.raises(InputError, match=r"five.npy: 5 columns: name them with --columns"):
        read_sweep(tmp_path / "five.npy")
    sw = read_sweep(tmp_path / "five.npy", PointsConfig(columns=("t", "x", "y", "z", "intensity")))
    np.testing.assert_array_equal(sw.points, SENSOR_PTS[0][:10])
    np.testing.assert_array_equal(sw.intensity, INTENSITY[:10])
    with pytest.raises(InputError, match=r"five.npy: 5 columns, but --columns names 4"):
        read_sweep(tmp_path / "five.npy", PointsConfig(columns=("x", "y", "z", "intensity")))
    np.savez(tmp_path / "p.npz", points=SENSOR_PTS[0][:10])
    sw = read_sweep(tmp_path / "p.npz")
    np.testing.assert_array_equal(sw.points, SENSOR_PTS[0][:10])
    assert sw.intensity is None
    np.savez(tmp_path / "q.npz", a=np.zeros(3))
    with pytest.raises(InputError, match=r"q.npz: no 'points' array and no x, y, z arrays"):
        read_sweep(tmp_path / "q.npz")
    b = np.c_[SENSOR_PTS[0][:10], INTENSITY[:10], np.ones(10)].astype(np.float32)
    (tmp_path / "five.bin").write_bytes(b.tobytes())
    sw = read_sweep(tmp_path / "five.bin", PointsConfig(bin_columns=5))
    np.testing.assert_array_equal(sw.intensity, INTENSITY[:10])
    with pytest.raises(InputError, match="not whole points of 4 float32"):
        read_sweep(tmp_path / "five.bin")
    with pytest.raises(InputError, match="--columns: must name x, y and z; z missing"):
        PointsConfig(columns=("x", "y", "intensity"))


def test_nan_points_are_refused_or_dropped(tmp_path):
    bad = SENSOR_PTS[1].copy()
    bad[[5, 9]] = np.nan
    d = _folder(tmp_path, "ascii.pcd", sweeps=[SENSOR_PTS[0], bad, SENSOR_PTS[2]])
    with pytest.raises(InputError, match=r"001_ascii.pcd: 2 points have NaN.*--drop-invalid"):
        convert_points(d, tmp_path / "a.h5")
    assert not (tmp_path / "a.h5").exists()
    with pytest.warns(UserWarning, match=r"dropped 2 invalid points .*: 2 in 001_ascii.pcd"):
        rep = convert_points(d, tmp_path / "b.h5", PointsConfig(drop_invalid=True))
    assert rep.invalid_dropped == {"001_ascii.pcd": 2} and rep.points == 3 * N - 2
    keep = np.ones(N, bool)
    keep[[5, 9]] = False
    with open_scene(tmp_path / "b.h5") as s:
        np.testing.assert_array_equal(s.frame(1).points, SENSOR_PTS[1][keep])
        np.testing.assert_array_equal(s.frame(1).intensity, INTENSITY[keep])


def _err(fn, *args, match, **kw):
    with pytest.raises(InputError, match=match) as e:
        fn(*args, **kw)
    assert "\n" not in str(e.value)  # one line
    return str(e.value)


def test_bad_inputs_are_one_line_errors_and_leave_nothing(tmp_path):
    out = tmp_path / "out.h5"
    _err(convert_points, tmp_path / "nope", out, match="nope: no such folder")
    (tmp_path / "empty").mkdir()
    _err(convert_points, tmp_path / "empty", out, match=r"empty: no sweep files \(.pcd")
    d = _folder(tmp_path, "bin")
    write_sweep(d / "extra.npy", SENSOR_PTS[0], INTENSITY)
    _err(convert_points, d, out, match=r"sweeps: mixed sweep kinds \(3 .bin, 1 .npy\)")
    (d / "extra.npy").unlink()
    # pose files: counts, layouts, non-rigid matrices
    p = write_poses(tmp_path / "p.txt", POSES[:2], "kitti")
    _err(convert_points, d, out, poses=p, match=r"p.txt: 2 poses for 3 sweeps in .*sweeps")
    p.write_text("1 2 3 4 5 6 7\n")
    _err(convert_points, d, out, poses=p, match=r"p.txt: 7 numbers per line: expected 12")
    write_poses(p, POSES, "4x4")
    _err(
        convert_points, d, out, PointsConfig(pose_format="kitti"), poses=p,
        match="line 2 has 16 numbers, a kitti pose file has 12",
    )  # fmt: skip
    p.write_text("2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n" * 3)
    _err(convert_points, d, out, poses=p, match="line 1: pose 0 is not a rigid transform")
    p.write_text("0.0 0 0 0 0 0 0 0\n" * 3)
    _err(convert_points, d, out, poses=p, match="line 1: the quaternion is zero")
    p.write_text("0.0 0 0 0 0 0 0 1\n0.0 0 0 0 0 0 0 1\n0.2 0 0 0 0 0 0 1\n")
    _err(convert_points, d, out, poses=p, match="line 2: the time is not after")
    # timestamps
    t = tmp_path / "t.txt"
    t.write_text("0\n0.1\n")
    _err(convert_points, d, out, timestamps=t, match=r"t.txt: 2 timestamps for 3 sweeps")
    t.write_text("0\nabc\n0.2\n")
    _err(convert_points, d, out, timestamps=t, match=r"t.txt: line 2: 'abc' is not a finite")
    _err(convert_points, d, out, timestamps=tmp_path / "no.txt", match="no.txt: no such file")
    # numbers that make no sense
    _err(PointsConfig, rate_hz=-10.0, match="rate_hz: must be > 0.0")
    _err(PointsConfig, sensor_height_m=-1.0, match="sensor_height_m: must be >= 0.0")
    _err(PointsConfig, bin_columns=2, match="bin_columns: must be >= 3")
    # OUT an existing folder
    (tmp_path / "dir.h5").mkdir()
    _err(convert_points, d, tmp_path / "dir.h5", match="dir.h5: is a folder")
    assert not out.exists() and not list(tmp_path.glob(".out.h5*"))


@pytest.mark.parametrize(
    ("name", "content", "match"),
    [
        ("0.pcd", b"garbage\n1 2 3\n", "not a readable PCD point cloud"),
        ("0.pcd", b"", "not a readable PCD point cloud"),
        ("0.pcd", _pcd_header(300, True).encode() + b"\0" * 100, "truncated or empty"),
        ("0.ply", b"ply\nformat nonsense\n", "not a readable PLY point cloud"),
        ("0.npy", b"\x93NUMPY garbage", "not a readable .npy array"),
        ("0.npz", b"PK not a zip", "not a readable .npz archive"),
        ("0.bin", b"\0" * 17, "17 bytes is not whole points of 4 float32"),
        ("0.bin", b"", "an empty sweep"),
    ],
)
def test_corrupt_sweeps_name_the_file(tmp_path, name, content, match):
    d = _folder(tmp_path, name.split(".")[1])
    (d / "001.x").write_text("ignored")
    bad = next(p for p in list_sweeps(d) if p.name.startswith("001"))
    bad.write_bytes(content)
    msg = _err(convert_points, d, tmp_path / "out.h5", match=match)
    assert bad.name in msg
    assert not (tmp_path / "out.h5").exists()


def test_pose_file_layouts_agree(tmp_path):
    got = {}
    for fmt in ("kitti", "4x4", "tum"):
        pf = read_pose_file(write_poses(tmp_path / f"{fmt}.txt", POSES, fmt))
        assert pf.format == fmt
        got[fmt] = pf.poses
    # 4 x 4 as blocks of four lines, comma-separated
    blocks = "".join(",".join(f"{v:.17g}" for v in r) + "\n" for P in POSES for r in P)
    (tmp_path / "blocks.txt").write_text(blocks)
    got["blocks"] = read_pose_file(tmp_path / "blocks.txt").poses
    for T in got.values():
        np.testing.assert_allclose(T, np.stack(POSES), atol=1e-12)
    tum = read_pose_file(tmp_path / "tum.txt")
    assert tum.timestamps_ns.tolist() == TUM_NS


def test_a_binary_pcd_with_other_fields_keeps_x_y_z_and_intensity(tmp_path):
    """A PCD as drivers write it: x y z intensity ring (uint16) time (float64)."""
    n = 20
    head = (
        "VERSION 0.7\nFIELDS x y z intensity ring time\nSIZE 4 4 4 4 2 8\n"
        f"TYPE F F F F U F\nCOUNT 1 1 1 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    rows = b"".join(
        struct.pack("<ffffHd", *SENSOR_PTS[0][k], INTENSITY[k], k % 16, 0.001 * k) for k in range(n)
    )
    (tmp_path / "a.pcd").write_bytes(head.encode() + rows)
    sw = read_sweep(tmp_path / "a.pcd")
    np.testing.assert_array_equal(sw.points, SENSOR_PTS[0][:n])
    np.testing.assert_array_equal(sw.intensity, INTENSITY[:n])
