"""label_scene / label_frames on tiny hand-built scenes: the progress callbacks, the context
label_frame reads, the per-stage seconds, the trace's cluster records and the ego motion
source and fitness. Each test labels its own scene of a few hundred or thousand points
(about 0.1 s each), so every test runs the code it checks."""

import warnings

import numpy as np
import pytest

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.coarse.window import label_frame, label_frames
from semanticflow_core.data import Frame, SceneWriter, open_scene
from semanticflow_core.trace import Trace
from tests.conftest import write_toy_scene

# Toy scenes have too few static points for ICP, which warns and falls back.
pytestmark = pytest.mark.filterwarnings("ignore:ICP rejected")

# The stages a frame's seconds are split into (benchmarks/bench_coarse.py's STAGES).
STAGES = {"ground", "dufomap", "ratio", "vote", "cluster", "consensus", "icp"}


def _recorder():
    calls = []
    return calls, lambda done, n: calls.append((done, n))


def test_label_scene_counts_1_to_n_once_per_pass(tmp_path):
    scene = open_scene(write_toy_scene(tmp_path / "toy.h5", frames=3))
    calls, progress = _recorder()
    labs = list(label_scene(scene, CoarseConfig(), progress=progress))
    assert len(labs) == 3
    assert calls == [(1, 3), (2, 3), (3, 3), (1, 3), (2, 3), (3, 3)]


def test_label_frames_hands_progress_on(tmp_path):
    scene = open_scene(write_toy_scene(tmp_path / "toy.h5", frames=3))
    calls, progress = _recorder()
    got = [i for i, _ in label_frames(scene, 0, 3, CoarseConfig(), 1, progress=progress)]
    assert got == [0, 1, 2]
    assert calls == [(1, 3), (2, 3), (3, 3), (1, 3), (2, 3), (3, 3)]


def test_label_frame_reads_two_frames_of_context_each_side(tmp_path):
    scene = open_scene(write_toy_scene(tmp_path / "toy.h5", frames=7))
    read = set()
    frame = scene.frame
    scene.frame = lambda i: read.add(i) or frame(i)
    lab = label_frame(scene, 3, CoarseConfig())
    assert lab.timestamp_ns == scene.timestamps[3]
    assert read == {1, 2, 3, 4, 5}


def test_every_frame_s_seconds_name_the_stages_and_nothing_else(tmp_path):
    scene = open_scene(write_toy_scene(tmp_path / "toy.h5", frames=3))
    for lab in label_scene(scene, CoarseConfig()):
        assert set(lab.seconds) == STAGES
        assert all(v >= 0 for v in lab.seconds.values())


def _room(step: float = 0.5) -> np.ndarray:
    """A static box room: floor at z = -1.5 and four walls 15 m away (planes for ICP)."""
    a = np.arange(-14.0, 14.01, step)
    z = np.arange(-1.5, 2.01, step)
    fx, fy = np.meshgrid(a, a)
    floor = np.c_[fx.ravel(), fy.ravel(), np.full(fx.size, -1.5)]
    wa, wz = np.meshgrid(a, z)
    wa, wz = wa.ravel(), wz.ravel()
    walls = [np.c_[np.full(wa.size, s), wa, wz] for s in (-15.0, 15.0)]
    walls += [np.c_[wa, np.full(wa.size, s), wz] for s in (-15.0, 15.0)]
    return np.concatenate([floor, *walls])


def _box(k: int) -> np.ndarray:
    """A 1 m cube of points 5 m ahead that moves 1 m along y each frame (world coordinates)."""
    g = np.arange(0.0, 1.01, 0.1)
    cube = np.stack(np.meshgrid(g, g, g), axis=-1).reshape(-1, 3)
    return cube + np.array([5.0, 1.0 * k, -1.0])


def _drive(path, points_per_frame, poses: bool, mover: bool = False):
    """The room seen from an ego 0.5 m further along x each frame (world = ego at k=0)."""
    world = _room()
    with SceneWriter(path) as w:
        for k, keep in enumerate(points_per_frame):
            pts = world[keep]
            if mover:
                pts = np.concatenate([pts, _box(k)])
            pts = pts - np.array([0.5 * k, 0.0, 0.0])
            pose = np.eye(4)
            pose[0, 3] = 0.5 * k
            w.add(
                Frame(
                    pts.astype(np.float32),
                    k * 100_000_000,
                    pose=pose if poses else None,
                    ground_mask=pts[:, 2] < -1.4,
                )
            )
    return open_scene(path)


def test_icp_between_frames_of_a_static_room_reports_its_fitness(tmp_path):
    full = slice(None)
    scene = _drive(tmp_path / "room.h5", [full, full, full], poses=True)
    labs = list(label_scene(scene, CoarseConfig()))
    for lab in labs[:-1]:
        assert lab.ego_source == "icp"
        np.testing.assert_allclose(lab.ego_motion[:3, 3], [-0.5, 0, 0], atol=0.01)
        assert 0.9 < lab.icp_fitness <= 1.0  # the same surfaces, seen again
        assert 0.0 <= lab.icp_rmse < 0.05
    assert np.isnan(labs[-1].icp_fitness) and labs[-1].ego_source == ""


def test_without_poses_a_failed_icp_keeps_the_previous_pair_s_motion(tmp_path):
    """Frames 0 and 1 are the full room (ICP finds the 0.5 m step); frame 2 holds 20
    points, too few for ICP, so pair 1 falls back to pair 0's motion (constant velocity)
    in both passes, reported as 'previous' (there is no pose to fall back on)."""
    full, few = slice(None), slice(0, 2000, 100)
    scene = _drive(tmp_path / "noposes.h5", [full, full, few], poses=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        labs = list(label_scene(scene, CoarseConfig()))
    assert any("too few static points" in str(w.message) for w in caught)
    np.testing.assert_allclose(labs[0].ego_motion[:3, 3], [-0.5, 0, 0], atol=0.01)
    assert labs[1].ego_source == "previous"
    np.testing.assert_allclose(labs[1].ego_motion[:3, 3], [-0.5, 0, 0], atol=0.01)
    np.testing.assert_allclose(labs[1].ego_motion[:3, :3], np.eye(3), atol=1e-3)


def test_trace_records_each_frame_s_clusters_before_and_after_consensus(tmp_path):
    full = slice(None)
    scene = _drive(tmp_path / "box.h5", [full, full, full], poses=True, mover=True)
    trace = Trace()
    labs = list(label_scene(scene, CoarseConfig(), trace=trace))
    n_box = len(_box(0))
    for lab in labs:
        assert lab.cluster_raw[-n_box:].any()  # the moving cube is clustered
        rec = trace.stage("coarse/clusters", lab.timestamp_ns)
        np.testing.assert_array_equal(rec["raw"], lab.cluster_raw)
        np.testing.assert_array_equal(rec["refined"], lab.cluster)
    assert trace.stage("coarse/clusters") == {}  # nothing recorded under no frame
