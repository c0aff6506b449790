"""Walkers at inference (model/walkers.py): a person-sized cluster the model left still
that moves over the frames around t gets its measured motion and an instance; a pole of
the same size, the model's own instances and the points it did not see stay as they were."""

import json

import h5py
import numpy as np
import pytest
import torch

from semanticflow_core.bench.run import run_bench
from semanticflow_core.categories import INDEX
from semanticflow_core.coarse.config import ClusterConfig
from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.data.frame import Frame
from semanticflow_core.geometry import transform_points
from semanticflow_core.losses.slow_targets import OtherFrame
from semanticflow_core.model import MODEL_PRESETS, SemanticFlowNet
from semanticflow_core.model.infer import infer_scene
from semanticflow_core.model.walkers import FrameWindow, WalkerConfig, add_walkers
from semanticflow_core.rigid import translation
from semanticflow_core.train.config import TrainConfig

V = np.array([0.0, 0.13, 0.0])  # 1.3 m/s at 10 Hz: a walker


def _person(rng, at, n=80):
    """Points on a 0.5 m wide, 1.7 m tall upright cylinder standing on z = 0."""
    a = rng.uniform(0, 2 * np.pi, n)
    return np.c_[at[0] + 0.25 * np.cos(a), at[1] + 0.25 * np.sin(a), rng.uniform(0.1, 1.7, n)]


def _world(rng, k):
    """Frame t+k's world, in t's coordinates: a walker at (6, −2) moving by V a sweep, a
    pole at (−5, 4) of the same size, and a car the model already made an instance."""
    car = np.c_[rng.uniform(10, 14, 300), rng.uniform(3, 5, 300), rng.uniform(0.2, 1.5, 300)]
    return _person(rng, (6.0, -2.0)) + k * V, _person(rng, (-5.0, 4.0)), car + [0.8 * k, 0, 0]


def test_a_walker_gets_its_measured_motion_and_an_instance_and_nothing_else_changes():
    rng = np.random.default_rng(0)
    walker, pole, car = _world(rng, 0)
    hidden = _person(rng, (2.0, 6.0))  # a walker too, but the network did not see it
    points = np.r_[walker, pole, car, hidden]
    ego = translation(np.array([-0.5, 0.0, 0.0]))  # the sensor drives +0.5 m along x
    ego_flow = (transform_points(ego, points) - points).astype(np.float32)
    flow = ego_flow.copy()
    flow[160:460] += [0.8, 0.0, 0.0]  # the model's car, on its instance 1
    instance = np.r_[np.zeros(160), np.ones(300), np.zeros(80)].astype(np.int32)
    seen = np.r_[np.ones(460, bool), np.zeros(80, bool)]
    others = []
    for k in (-4, -3, -2, -1, 1, 2, 3, 4):
        w, p, c = _world(rng, k)
        others.append(OtherFrame(k, np.r_[w, p, c, _person(rng, (2.0, 6.0)) + k * V],
                                 np.zeros(540, bool)))  # fmt: skip
    got = add_walkers(points, flow, instance, seen, others, ego, 0.0, ClusterConfig())
    assert (got.instance[:80] == 2).all()  # a new id after the model's last
    want = transform_points(ego, walker + V) - walker  # p + v, carried into t+1
    np.testing.assert_allclose(got.flow[:80], want, atol=0.02)
    np.testing.assert_allclose(got.velocity[:80].mean(0)[:2], V[:2], atol=0.015)
    assert got.mask.tolist() == [True] * 80 + [False] * 460
    np.testing.assert_array_equal(got.flow[80:], flow[80:])  # pole, car, unseen: as given
    np.testing.assert_array_equal(got.instance[80:], instance[80:])
    # a walker's base more than find.max_base_m above the ground is no person
    high = add_walkers(points, flow, instance, seen, others, ego, -1.0, ClusterConfig())
    assert not high.mask.any()
    assert (high.instance == instance).all()
    # with fewer frames than fit.min_fits around t nothing is measured
    two = add_walkers(points, flow, instance, seen, others[3:5], ego, 0.0, ClusterConfig())
    assert not two.mask.any()


def _sequence(path, frames=9):
    """A sensor driving +0.5 m a sweep past a walker, a pole and a wall, over flat ground
    (poses and the scene's ground mask), with the walker at (6, −2) in frame 0."""
    rng = np.random.default_rng(1)
    with SceneWriter(path) as w:
        for i in range(frames):
            world = np.r_[
                _person(rng, (6.0, -2.0)) + i * V,
                _person(rng, (-5.0, 4.0)),
                np.c_[rng.uniform(-5, 10, 600), np.full(600, 8.0), rng.uniform(0, 3, 600)],
                np.c_[rng.uniform(-10, 15, 800), rng.uniform(-10, 10, 800), np.zeros(800)],
                [[40.0 + 0.5 * i, 0.0, 1.0]] * 20,  # beyond the 32 m crop of frame i
            ]
            pose = translation(np.array([0.5 * i, 0.0, 0.0]))
            pts = (world - pose[:3, 3]).astype(np.float32)
            ground = np.r_[np.zeros(760, bool), np.ones(800, bool), np.zeros(20, bool)]
            # flow labels: F_ego (the sensor's +0.5 m) everywhere, the walker's V beside it
            flow = np.tile([-0.5, 0.0, 0.0], (len(pts), 1)).astype(np.float32)
            flow[:80] += V
            ids = np.r_[np.ones(80), np.zeros(len(pts) - 80)].astype(np.int32)
            cat = np.where(ids > 0, INDEX["PEDESTRIAN"], 0).astype(np.uint8)
            valid = np.ones(len(pts), bool)
            w.add(Frame(pts, 100_000_000 * i, pose=pose, ground_mask=ground, flow=flow,
                        flow_valid=valid, category=cat, instance_id=ids))  # fmt: skip
    return path


def test_the_window_brings_the_frames_it_needs_into_t_seen_points_only(tmp_path):
    with open_scene(_sequence(tmp_path / "s.h5")) as scene:
        win = FrameWindow(scene, 32.0, True, ClusterConfig(), WalkerConfig(span=4))
        others = win.others(2)
        assert [o.k for o in others] == [-2, -1, 1, 2, 3, 4]  # frames 0-6
        for o in others:
            assert len(o.points) == 760  # no ground, nothing beyond the crop
            assert not o.dynamic.any()
            pole = o.points[80:160]  # still in the world: where frame 2 sees it
            np.testing.assert_allclose(pole[:, :2].mean(0), [-5.0 - 1.0, 4.0], atol=0.1)
            walker = o.points[:80]
            np.testing.assert_allclose(walker[:, :2].mean(0), [6.0 - 1.0, -2.0 + (2 + o.k) * 0.13],
                                       atol=0.1)  # fmt: skip
        assert win.ground_z(2) == pytest.approx(0.0)
        win.others(7)  # frames 0-2 fall behind the window and are let go
        assert min(win._seen) == 3


def test_infer_walkers_writes_the_walker_as_one_track_moving_at_its_speed(tmp_path):
    path = _sequence(tmp_path / "s.h5")
    torch.manual_seed(0)
    model = SemanticFlowNet(MODEL_PRESETS["tiny"]).eval()  # zero heads: F_ego, no instances
    with open_scene(path) as scene:
        infer_scene(model, scene, tmp_path / "plain.h5", 32.0, True, {})
        infer_scene(model, scene, tmp_path / "walk.h5", 32.0, True, {}, walkers=WalkerConfig())
    with h5py.File(tmp_path / "plain.h5") as plain, h5py.File(tmp_path / "walk.h5") as walk:
        keys = sorted(walk.keys())
        assert len(keys) == 8
        tracks = set()
        for k in keys:
            assert not plain[k]["instance"][()].any()  # the network alone: no instances
            inst, track = walk[k]["instance"][()], walk[k]["track"][()]
            assert (inst[:80] > 0).all() and not inst[80:].any()
            tracks |= set(track[:80].tolist())
            flow, ego = walk[k]["flow"][()], plain[k]["flow"][()]
            np.testing.assert_allclose((flow - ego)[:80].mean(0), V, atol=0.02)
            np.testing.assert_array_equal(flow[80:], ego[80:])
        assert len(tracks) == 1  # one object, one id over the 8 pairs
        summary = json.loads(walk.attrs["tracks"])
        assert [t["mean_speed_mps"] for t in summary] == pytest.approx([1.3], abs=0.2)


def test_bench_scores_the_walkers_route_beside_the_raw_network(tmp_path):
    path = _sequence(tmp_path / "s.h5")
    torch.manual_seed(0)
    model = SemanticFlowNet(MODEL_PRESETS["tiny"]).eval()  # F_ego, no instances
    rows = {
        r.name: r.row()
        for r in run_bench([path], ["semanticflow", "semanticflow_walkers"], model, TrainConfig())
    }
    raw, walk = rows["semanticflow"], rows["semanticflow_walkers"]
    assert raw["fd"] == pytest.approx(0.13, abs=1e-3)  # the walker given no motion
    assert walk["fd"] < 0.02
    assert raw["bucketed"]["PEDESTRIAN"] == pytest.approx(1.0, abs=0.01)  # 1 = no motion
    assert walk["bucketed"]["PEDESTRIAN"] < 0.15
    assert walk["bs"] == raw["bs"] == pytest.approx(0.0, abs=1e-6)  # the pole stays put
    assert raw["pq"] == 0.0 and walk["pq"] == pytest.approx(1.0)  # found in every frame
    assert walk["s_assoc_flow"] == pytest.approx(1.0)  # one track over the 8 pairs
