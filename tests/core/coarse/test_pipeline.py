"""The coarse stage end to end on simulated scenes, with and without poses."""

import dataclasses
import warnings

import numpy as np
import pytest

from semanticflow_core.coarse.config import PRESETS, CoarseConfig
from semanticflow_core.coarse.labels_file import open_labels, up_to_date, write_labels
from semanticflow_core.coarse.pipeline import chain_pose, label_scene, neighbour_motion
from semanticflow_core.coarse.report import quality_report
from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.geometry import inv_se3, rot_zyx, transform_points
from semanticflow_core.sim import WorldConfig, simulate_scene
from semanticflow_core.trace import Trace
from tests.conftest import SMALL_SIM


@pytest.fixture(scope="module")
def labelled(sim_scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("labels") / "s.labels.h5"
    scene = open_scene(sim_scene)
    trace = Trace()
    write_labels(out, scene, label_scene(scene, CoarseConfig(), trace=trace), CoarseConfig())
    return scene, open_labels(out, scene), trace


def test_every_frame_gets_labels_that_fit_the_scene(labelled):
    scene, labels, _ = labelled
    assert labels.timestamps == scene.timestamps
    for i in range(len(scene)):
        lab = labels.frame(i, expected_points=scene.num_points(i))
        assert lab.dufo.dtype == np.uint8 and lab.cluster.dtype == np.int32
        assert not lab.dufo[lab.ground].any()  # ground is never dynamic
        assert (lab.cluster[lab.dufo == 0] == 0).all()  # clusters only on ψ points
        assert (lab.ego_motion is None) == (i == len(scene) - 1)
    assert labels.attrs["config_digest"] == CoarseConfig().digest()


def test_quality_on_the_simulator(labelled):
    scene, labels, _ = labelled
    s = quality_report(scene, labels).summary()
    # Measured: ψ IoU 0.982, precision 0.990, recall 0.992; ego 1.9 mm (max 3.0 mm) and
    # 0.006° (max 0.008°); cluster F1 0.917 (0.88 before consensus), PQ 0.813.
    assert s["psi_iou"] > 0.97 and s["psi_precision"] > 0.98 and s["psi_recall"] > 0.98
    assert s["ego_trans_err_max_m"] < 0.005 and s["ego_rot_err_max_deg"] < 0.015
    assert s["cluster_f1"] > 0.88 and s["cluster_pq"] > 0.78
    assert s["cluster_f1"] > s["cluster_f1_before_consensus"]  # consensus helps here


def test_trace_holds_every_stage(labelled):
    scene, _, trace = labelled
    ts = scene.timestamps[1]
    assert set(trace.stages(ts)) >= {
        "coarse/ground",
        "coarse/dynamic",
        "coarse/clusters",
        "coarse/ego",
    }
    d = trace.stage("coarse/dynamic", ts)
    assert {"dufomap", "ratio", "ratio_test", "combined", "psi"} <= set(d)
    assert len(d["psi"]) == scene.num_points(1)
    ego = trace.stage("coarse/ego", ts)
    assert len(ego["residual"]) == len(ego["source_points"]) > 100
    assert np.median(ego["residual"]) < 0.03  # point-to-plane, 2 cm range noise
    assert np.median(ego["distance"]) > np.median(ego["residual"])
    assert trace.stage("coarse/clusters", ts)["raw"].shape == (scene.num_points(1),)


def test_no_trace_costs_nothing_and_gives_the_same_labels(sim_scene, labelled):
    _, labels, _ = labelled
    scene = open_scene(sim_scene)
    again = next(iter(label_scene(scene, CoarseConfig())))
    np.testing.assert_array_equal(again.dufo, labels.frame(0).dufo)
    np.testing.assert_array_equal(again.cluster, labels.frame(0).cluster)


def _strip(src, dst, frames=None, pose=True):
    s = open_scene(src)
    with SceneWriter(dst) as w:
        for i in range(len(s) if frames is None else frames):
            f = s.frame(i)
            w.add(f if pose else dataclasses.replace(f, pose=None))
    return open_scene(dst)


def test_scene_without_poses_estimates_ego_motion(sim_scene, tmp_path, labelled):
    truth = open_scene(sim_scene)
    scene = _strip(sim_scene, tmp_path / "noposes.h5", pose=False)
    assert scene.pair(0).ego_motion is None
    labels = list(label_scene(scene, CoarseConfig()))
    for i, lab in enumerate(labels[:-1]):
        gt = truth.pair(i).ego_motion
        assert lab.ego_source == "icp"
        assert np.linalg.norm(lab.ego_motion[:3, 3] - gt[:3, 3]) < 0.05
    # DUFOMap ran on poses chained from ICP: ψ as with the true poses (IoU 1.0 measured;
    # poses chained the wrong way round give 0.96)
    with_poses = labelled[1]
    for i, lab in enumerate(labels):
        a, b = lab.dufo.astype(bool), with_poses.frame(i).dufo.astype(bool)
        assert b.sum() > 100 and (a & b).sum() / (a | b).sum() > 0.99


def _turning_drive(n=5):
    """World←ego poses of an ego that yaws 8° and pitches 0.6° a frame while it drives,
    and one static world seen from each of them."""
    poses = []
    for k in range(n):
        T = np.eye(4)
        T[:3, :3] = rot_zyx(0.14 * k, 0.01 * k, 0.0)
        T[:3, 3] = [1.2 * k, 0.3 * k**2, 0.05 * k]
        poses.append(T)
    world = np.random.default_rng(0).uniform(-20, 20, (50, 3))
    frames = [transform_points(inv_se3(T), world) for T in poses]
    motions = [inv_se3(poses[k + 1]) @ poses[k] for k in range(n - 1)]
    return poses, frames, motions


def test_neighbours_land_on_frame_t_under_a_turning_ego():
    """Consensus compares frame t's clusters with t−1's and t+1's moved into t's
    coordinates: a static world seen from a turning ego lands on itself."""
    _, frames, motions = _turning_drive()
    for t in range(len(frames)):
        for j in (t - 1, t + 1):
            m = neighbour_motion(motions, t, j)
            if j < 0 or j >= len(frames):
                assert m is None
            else:
                np.testing.assert_allclose(transform_points(m, frames[j]), frames[t], atol=1e-4)


def test_poses_chained_from_ego_motions_are_the_true_ones():
    poses, _, motions = _turning_drive()
    chained = [chain_pose(None, None)]
    for k in range(1, len(poses)):
        chained.append(chain_pose(chained[-1], motions[k - 1]))
    for T, got in zip(poses, chained, strict=True):
        np.testing.assert_allclose(got, inv_se3(poses[0]) @ T, atol=1e-9)


def test_one_frame_scene(sim_scene, tmp_path):
    scene = _strip(sim_scene, tmp_path / "one.h5", frames=1)
    (lab,) = list(label_scene(scene, CoarseConfig()))
    assert lab.ego_motion is None and len(lab.dufo) == scene.num_points(0)


def test_a_street_with_nothing_moving(tmp_path):
    still = WorldConfig(straight_cars=0, turning_cars=0, walking_pedestrians=0, cyclists=0)
    cfg = dataclasses.replace(SMALL_SIM, frames=3, world=still)
    simulate_scene(cfg, tmp_path / "still.h5")
    scene = open_scene(tmp_path / "still.h5")
    for lab in label_scene(scene, CoarseConfig()):
        assert lab.dufo.mean() < 0.01  # (almost) nothing is called dynamic


def test_cache_knows_config_and_scene(labelled, sim_scene, tmp_path):
    scene, labels, _ = labelled
    assert up_to_date(labels.path, scene, CoarseConfig())
    assert not up_to_date(labels.path, scene, PRESETS["seflow"])
    other = _strip(sim_scene, tmp_path / "short.h5", frames=2)
    assert not up_to_date(labels.path, other, CoarseConfig())
    with pytest.raises(InputError, match="timestamps are not those of short.h5"):
        open_labels(labels.path, other)


def test_every_point_moving(sim_scene, tmp_path):
    """The whole non-ground world jumps 3 m while the poses say the ego stood still."""
    f = open_scene(sim_scene).frame(0)
    ng = ~f.ground_mask
    moved = f.points.copy()
    moved[ng] += np.array([3.0, 0.0, 0.0], np.float32)
    with SceneWriter(tmp_path / "jump.h5") as w:
        w.add(dataclasses.replace(f, pose=np.eye(4), flow=None, flow_valid=None))
        w.add(
            dataclasses.replace(
                f,
                points=moved,
                timestamp_ns=f.timestamp_ns + 10**8,
                pose=np.eye(4),
                flow=None,
                flow_valid=None,
            )
        )
    scene = open_scene(tmp_path / "jump.h5")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        first, second = list(label_scene(scene, CoarseConfig()))
    # Walls parallel to the jump land on themselves (the aperture problem), so not all of
    # the world can look moved; most of it must, and nothing may crash.
    assert first.dufo[ng].mean() > 0.6 and second.dufo[ng].mean() > 0.6
    assert first.ego_source in {"icp", "pose"}
    np.testing.assert_allclose(first.ego_motion[:3, 3], 0.0, atol=1.0)


def test_the_trace_names_the_ego_and_ground_stages_entries(sim_scene, tmp_path):
    """What the Rerun logger reads under coarse/ego and coarse/ground, by name (its own
    labelling of two frames: mutmut credits a module fixture's work to one test only)."""
    scene = _strip(sim_scene, tmp_path / "two.h5", frames=2)
    trace = Trace()
    first = next(iter(label_scene(scene, CoarseConfig(), trace=trace)))
    ts = scene.timestamps[0]
    ego = trace.stage("coarse/ego", ts)
    assert {"source_points", "target_points", "residual", "distance", "transform", "fitness",
            "rmse", "source"} <= set(ego)  # fmt: skip
    assert ego["target_points"].shape[1] == 3 and len(ego["residual"]) == len(ego["distance"])
    assert float(ego["fitness"]) == pytest.approx(first.icp_fitness) and first.icp_fitness > 0.5
    ground = trace.stage("coarse/ground", ts)
    assert str(ground["method"]) == "scene"  # the simulator stores its ground mask
    assert np.array_equal(ground["mask"], first.ground)


def test_hdbscan_and_an_empty_frame():
    from semanticflow_core.coarse.cluster import cluster_points
    from semanticflow_core.coarse.config import ClusterConfig, GroundConfig
    from semanticflow_core.coarse.ground import grid_ground

    rng = np.random.default_rng(0)
    blobs = np.concatenate([rng.normal(0, 0.2, (40, 3)), rng.normal([10, 0, 0], 0.2, (40, 3))])
    ids = cluster_points(blobs, ClusterConfig(method="hdbscan"))
    assert len(set(ids[:40])) == 1 and len(set(ids[40:])) == 1 and ids[0] != ids[40] > 0
    g = grid_ground(np.zeros((0, 3)), GroundConfig())
    assert g.shape == (0,) and g.dtype == bool
