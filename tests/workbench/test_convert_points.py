"""A user's own sweeps end to end: PCD files and a TUM pose file, written here from a
static world (ground, walls, boxes) seen by a sensor that drives ~1 m a sweep with a small
yaw, go through ``convert points``, ``label``, ``infer``, ``log --save`` and ``eval`` (the
harm report: poses, no flow labels)."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from semanticflow_core.coarse.labels_file import default_labels_path, open_labels
from semanticflow_core.data import open_scene
from semanticflow_core.eval.ego import ego_motion_error
from semanticflow_core.geometry import inv_se3, make_se3, rot_zyx
from workbench.cli import main
from workbench.rerun_log import entities as E
from workbench.rerun_log.readback import read_recording

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints" / "tiny.pt"
FRAMES = 5
HEIGHT = 1.8  # the sensor above the ground
T0 = 1_650_000_000.0  # TUM times (s)
#: world boxes (xmin, xmax, ymin, ymax, height): two long walls and four objects
BOXES = np.array([
    [-20, 45, 9.0, 9.5, 3.5], [-20, 45, -10.5, -10.0, 2.5], [10, 12.5, 3, 5, 2.0],
    [18, 21, -6, -3.5, 1.5], [28, 29, 1.5, 6, 2.5], [4, 6, -5, -4, 1.0],
])  # fmt: skip
#: the car's own returns: a patch of its roof just below the sensor (sensor frame)
ROOF = 40


def _sensor_poses() -> list[np.ndarray]:
    """world <- sensor: 1 m a sweep forward, turning 0.03 rad a sweep, a little pitch and
    roll from the suspension."""
    out, yaw, pos = [], 0.0, np.array([0.0, 0.0, HEIGHT])
    for k in range(FRAMES):
        out.append(make_se3(rot_zyx(yaw, 0.01 * (-1) ** k, 0.005 * k), pos.copy()))
        pos = pos + 1.0 * np.array([np.cos(yaw), np.sin(yaw), 0.0])
        yaw += 0.03
    return out


def _cast(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A 16-beam LiDAR at pose P cast onto the world: (N, 3) points in the sensor frame
    and their intensity."""
    elev = np.radians(np.linspace(-24.0, 4.0, 16))
    azim = np.radians(np.arange(0.0, 360.0, 0.9))
    e, a = np.meshgrid(elev, azim, indexing="ij")
    d_s = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)
    d = d_s @ P[:3, :3].T
    o = P[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_best = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)  # the ground, z = 0
        kind = np.zeros(len(d), int)
        for b in BOXES:  # slabs of an axis-aligned box
            lo, hi = np.array([b[0], b[2], 0.0]), np.array([b[1], b[3], b[4]])
            t1, t2 = (lo - o) / d, (hi - o) / d
            near = np.nanmax(np.minimum(t1, t2), axis=1)
            far = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (near <= far) & (near > 0) & (near < t_best)
            t_best = np.where(hit, near, t_best)
            kind[hit] = 1
    keep = t_best < 40.0
    pts = d_s[keep] * t_best[keep, None]
    return pts, np.where(kind[keep] == 1, 120.0, 30.0)


def _write_pcd(path: Path, pts: np.ndarray, inten: np.ndarray) -> None:
    a = np.c_[pts, inten].astype("<f4")
    head = (
        "VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        f"WIDTH {len(a)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(a)}\nDATA binary\n"
    )
    path.write_bytes(head.encode() + a.tobytes())


@pytest.fixture(scope="module")
def user_folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("mine")
    sweeps = root / "sweeps"
    sweeps.mkdir()
    poses = _sensor_poses()
    rng = np.random.default_rng(0)
    counts = []
    for k, P in enumerate(poses):
        pts, inten = _cast(P)
        roof = np.c_[
            rng.uniform(-1.2, 0.8, ROOF), rng.uniform(-0.8, 0.8, ROOF), np.full(ROOF, -0.2)
        ]
        pts = np.vstack([pts, roof])
        _write_pcd(sweeps / f"frame_{k}.pcd", pts, np.r_[inten, np.full(ROOF, 200.0)])
        counts.append(len(pts))
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for k, P in enumerate(poses):
        q = Rotation.from_matrix(P[:3, :3]).as_quat()
        vals = " ".join(f"{v:.12f}" for v in (*P[:3, 3], *q))
        lines.append(f"{T0 + 0.1 * k:.6f} {vals}")
    (root / "poses_tum.txt").write_text("\n".join(lines) + "\n")
    return root, poses, counts


@pytest.fixture(scope="module")
def pipeline(user_folder, tmp_path_factory):
    """Every command of the issue, in order: their exit codes and what they printed."""
    root, _, _ = user_folder
    out = tmp_path_factory.mktemp("run")
    scene, pred, rrd, metrics = out / "mine.h5", out / "pred.h5", out / "x.rrd", out / "m.json"
    printed = {}

    def call(name, argv):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = main(argv)
        printed[name] = buf.getvalue()
        return rc

    rcs = {
        "convert": call(
            "convert",
            [
                "convert",
                "points",
                str(root / "sweeps"),
                str(scene),
                "--poses",
                str(root / "poses_tum.txt"),
                "--sensor-height",
                str(HEIGHT),
                "--ego-box=-1.5,1.0,-1.0,1.0",
            ],
        ),  # fmt: skip
        "label": call("label", ["label", str(scene)]),
        "infer": call(
            "infer", ["infer", str(scene), "--checkpoint", str(CKPT), "--out", str(pred)]
        ),
        "log": call(
            "log",
            [
                "log",
                str(scene),
                "--checkpoint",
                str(CKPT),
                "--frames",
                "1:3",
                "--context",
                "1",
                "--save",
                str(rrd),
            ],
        ),  # fmt: skip
        "eval": call("eval", ["eval", str(pred), "--gt", str(scene), "--json", str(metrics)]),
    }
    return rcs, printed, scene, pred, rrd, metrics


def test_every_command_succeeds(pipeline):
    rcs, printed, *_ = pipeline
    assert rcs == dict.fromkeys(("convert", "label", "infer", "log", "eval"), 0), printed


def test_the_scene_holds_the_sweeps_in_the_ego_frame_with_the_tum_poses(user_folder, pipeline):
    _, poses, counts = user_folder
    _, printed, scene, *_ = pipeline
    assert f"({FRAMES} frames" in printed["convert"] and "poses tum" in printed["convert"]
    # the roof patch, every one of its points, is what the ego box dropped
    assert f"ego box: dropped {FRAMES * ROOF} of {sum(counts)} points" in printed["convert"]
    lift = make_se3(np.eye(3), np.array([0.0, 0.0, HEIGHT]))
    with open_scene(scene) as s:
        assert s.attrs["source"] == "points" and len(s) == FRAMES
        assert s.timestamps == [round((T0 + 0.1 * k) * 1e9) for k in range(FRAMES)]
        for k, f in enumerate(s.frames()):
            assert f.num_points == counts[k] - ROOF
            np.testing.assert_allclose(f.sensor_pose, lift)
            np.testing.assert_allclose(f.pose, poses[k] @ inv_se3(lift), atol=1e-9)
            world = f.points.astype(np.float64) @ f.pose[:3, :3].T + f.pose[:3, 3]
            # the ground of the world is at z = 0 and makes most of the sweep; nothing
            # lies below it (the roof's returns were dropped)
            assert 0.5 < (np.abs(world[:, 2]) < 1e-4).mean() < 0.95
            assert world[:, 2].min() > -1e-4


def test_the_coarse_ego_estimate_matches_the_tum_poses(pipeline):
    _, printed, scene, *_ = pipeline
    assert "labelled" in printed["label"]
    with open_scene(scene) as s:
        labels = open_labels(default_labels_path(scene), s)
        for i in range(s.num_pairs):
            lab = labels.frame(i)
            assert lab.ego_source == "icp"  # ICP's own answer, not the pose fallback
            t, r = ego_motion_error(lab.ego_motion, s.pair(i).ego_motion)
            assert t < 0.01 and r < 0.05, (i, t, r)


def test_the_recording_holds_the_sweeps(pipeline):
    _, _, scene, _, rrd, _ = pipeline
    assert rrd.is_file() and rrd.stat().st_size > 50_000
    rec = read_recording(rrd)
    assert {E.PC0, E.EGO, E.FLOW_PRED} <= rec.entities
    assert {r.times["frame"] for r in rec.rows[E.PC0]} == {1, 2}
    with open_scene(scene) as s:
        pose = s.frame(1).pose
    tr = rec.one(E.EGO, frame=1)
    np.testing.assert_allclose(tr.array("Transform3D:translation")[0], pose[:3, 3], atol=1e-5)


def test_the_harm_report_of_a_static_world_is_small(pipeline):
    _, printed, _, _, _, metrics = pipeline
    assert f"harm ({FRAMES - 1} pairs; it needs no flow labels)" in printed["eval"]
    m = json.loads(metrics.read_text())
    h = m["harm"]["pooled"]
    assert m["frames"] == 0 and h["pairs"] == FRAMES - 1 and h["points"] > 1000
    # the world does not move: the model's flow stays near the poses' ego flow
    assert h["median_m"] < 0.02
    assert h["above"]["0.1"]["share"] < 0.05


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, user_folder):
    root, _, _ = user_folder
    cases = [
        (["convert", "points", str(tmp_path / "nope"), str(tmp_path / "a.h5")],
         "nope: no such folder"),
        (["convert", "kitti", str(tmp_path / "nope"), str(tmp_path / "a.h5")],
         "nope: no such folder"),
        (["convert", "points", str(root / "sweeps"), str(tmp_path / "a.h5"), "--rate", "-1"],
         "--rate: must be > 0"),
        (["convert", "points", str(root / "sweeps"), str(tmp_path / "a.h5"),
          "--ego-box", "1,0,0,1"], "--ego-box: must be finite with XMIN < XMAX"),
        (["convert", "points", str(root / "sweeps"), str(tmp_path / "a.h5"),
          "--ego-box", "1,2,3"], "--ego-box: expected 4 numbers"),
        (["convert", "points", str(root / "sweeps"), str(tmp_path),
          "--poses", str(root / "poses_tum.txt")], "is a folder"),
        (["convert", "points", str(root / "sweeps"), str(tmp_path / "a.h5"),
          "--poses", str(root / "sweeps" / "frame_0.pcd")], "frame_0.pcd: not a text file"),
    ]  # fmt: skip
    for argv, msg in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and msg in err, (argv, err)
    assert not (tmp_path / "a.h5").exists()


def test_a_2_hz_folder_warns_in_one_line(user_folder, tmp_path, capsys):
    root, _, _ = user_folder
    out = tmp_path / "slow.h5"
    argv = ["convert", "points", str(root / "sweeps"), str(out), "--rate", "2"]
    assert main([*argv, "--sensor-height", "1.8"]) == 0  # its height: no ground warning
    cap = capsys.readouterr()
    warn = [e for e in cap.err.splitlines() if e.startswith("semanticflow: warning:")]
    assert len(warn) == 1 and "0.5 s (2 Hz), far from 0.1 s" in warn[0]
    assert "no poses (ego motion is estimated)" in cap.out
    with open_scene(out) as s:
        assert s.timestamps[1] == 500_000_000 and not s.has_key(0, "pose")
