"""Shared fixtures: small simulated scenes and the shared AV2 log (skipped when absent)."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from semanticflow_core.data import Frame, SceneWriter, open_scene
from semanticflow_core.sim import LidarConfig, SimConfig, simulate_scene

REPO = Path(__file__).resolve().parents[1]
# ../shared beside the checkout; SEMANTICFLOW_SHARED points elsewhere (make mutation runs
# the tests from a copy of the tree in mutants/)
SHARED = Path(os.environ.get("SEMANTICFLOW_SHARED", REPO.parent / "shared"))
AV2_LOG = SHARED / "data" / "av2" / "sensor" / "val" / "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"

#: A light simulator setting for tests: the default world, fewer firings per revolution.
SMALL_SIM = SimConfig(frames=4, seed=11, lidar=LidarConfig(azimuth_steps=900))


# `make test` runs on two workers (pytest-xdist, --dist loadgroup): the tests that take
# `log --serve`'s fixed ports (rerun's gRPC 9876 and web 9090) share one worker.
SERVE_PORTS = "rerun-serve-ports"

KITTI_SEQ = SHARED / "data" / "kitti" / "odometry" / "sequences" / "00"


@pytest.fixture(scope="session")
def kitti_seq() -> Path:
    if not (KITTI_SEQ / "velodyne").is_dir():
        pytest.skip(f"shared KITTI sequence not found at {KITTI_SEQ} (../shared is absent)")
    return KITTI_SEQ


def kitti_first_sweeps(kitti_seq: Path, root: Path, n: int = 3) -> Path:
    """A KITTI sequence folder under ``root`` holding the shared sequence's first ``n``
    sweeps (links), its calibration and its poses: a real scene small enough to convert."""
    seq = root / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    for i in range(n):
        name = f"{i:06d}.bin"
        (seq / "velodyne" / name).symlink_to(kitti_seq / "velodyne" / name)
    (seq / "calib.txt").symlink_to(kitti_seq / "calib.txt")
    (root / "poses").mkdir()
    (root / "poses" / "00.txt").symlink_to(kitti_seq.parent.parent / "poses" / "00.txt")
    return seq


@pytest.fixture(scope="session")
def av2_log() -> Path:
    if not (AV2_LOG / "sensors" / "lidar").is_dir():
        pytest.skip(f"shared AV2 log not found at {AV2_LOG} (../shared is absent)")
    return AV2_LOG


@pytest.fixture(scope="session")
def sim_scene(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("sim") / "scene.h5"
    simulate_scene(SMALL_SIM, path)
    return path


@pytest.fixture(scope="session")
def sim_scene_noiseless(tmp_path_factory) -> Path:
    cfg = dataclasses.replace(
        SMALL_SIM,
        lidar=dataclasses.replace(
            SMALL_SIM.lidar, range_noise_m=0.0, dropout=0.0, azimuth_steps=1800
        ),
    )
    path = tmp_path_factory.mktemp("sim") / "noiseless.h5"
    simulate_scene(cfg, path)
    return path


def toy_frame(ts: int, n: int = 100, seed: int = 0, **kw) -> Frame:
    """A random frame with poses and a zero flow, for format tests."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-20, 20, (n, 3)).astype(np.float32)
    fields = dict(
        points=pts,
        timestamp_ns=ts,
        pose=np.eye(4),
        ground_mask=pts[:, 2] < -10,
        flow=np.zeros((n, 3), np.float32),
        flow_valid=np.ones(n, bool),
        category=np.zeros(n, np.uint8),
        instance_id=np.zeros(n, np.int32),
    )
    fields.update(kw)
    return Frame(**fields)


def write_toy_scene(path: Path, frames: int = 3, n: int = 100) -> Path:
    with SceneWriter(path) as w:
        for i in range(frames):
            w.add(toy_frame(i * 100_000_000, n, seed=i), ego_motion=np.eye(4))
    return path


def fuzz(examples: int):
    """Hypothesis settings of the property-based reader tests: no deadline (a loaded CI
    machine is slow), tmp_path reused across examples (each writes its file anew)."""
    from hypothesis import HealthCheck, settings

    return settings(
        max_examples=examples,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )


def strip_flow_labels(src: Path, dst: Path) -> Path:
    """A copy of scene ``src`` without its flow labels (poses and ground kept): what a
    user's own real logs look like."""
    with open_scene(src) as scene, SceneWriter(dst) as w:
        for i in range(len(scene)):
            f = scene.frame(i)
            w.add(
                dataclasses.replace(f, flow=None, flow_valid=None, category=None, instance_id=None)
            )
    return dst
