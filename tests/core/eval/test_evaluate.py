"""``evaluate`` end to end on a simulated scene: what the evaluation mask keeps out."""

import dataclasses

import h5py
import numpy as np
import pytest

from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.eval.evaluate import evaluate
from semanticflow_core.eval.flow import REGION_PRESETS, bucket_table, eval_mask
from semanticflow_core.eval.harm import HarmConfig
from semanticflow_core.eval.objects import dynamic_objects
from tests.conftest import strip_flow_labels


def _write(path, scene, flow_of):
    with h5py.File(path, "w") as f:
        for i, pair in enumerate(scene.pairs()):
            g = f.create_group(str(pair.frame0.timestamp_ns))
            g.create_dataset("flow", data=flow_of(i, pair).astype(np.float32))
            g.create_dataset("label", data=dynamic_objects(pair))
    return path


def test_errors_on_ground_or_outside_the_box_change_no_score(sim_scene, tmp_path):
    """Every flow score, the bucketed ones included, is over the evaluation mask: 2 m of
    error on ground points and on points beyond 35 m changes none of them."""
    scene = open_scene(sim_scene)
    half = REGION_PRESETS["opensceneflow"].half_extent_m
    rng = np.random.default_rng(0)
    noise = {i: rng.normal(0, 0.03, (p.frame0.num_points, 3)) for i, p in enumerate(scene.pairs())}

    def good(i, pair):  # a plausible prediction: the truth plus a few cm
        return pair.frame0.flow + noise[i]

    def outside(pair):
        f = pair.frame0
        return f.ground_mask | np.any(np.abs(f.points[:, :2]) > half, axis=1)

    def bad(i, pair):
        return good(i, pair) + outside(pair)[:, None] * np.array([2.0, -2.0, 0.0])

    n_out = sum(int((outside(p) & p.frame0.valid_flow_mask()).sum()) for p in scene.pairs())
    far = sum(int(np.any(np.abs(p.frame0.points[:, :2]) > half, axis=1).sum())
              for p in scene.pairs())  # fmt: skip
    assert n_out > 5000 and far > 500  # both kinds of point are really there
    a = evaluate(_write(tmp_path / "a.h5", scene, good), scene)
    b = evaluate(_write(tmp_path / "b.h5", scene, bad), scene)
    np.testing.assert_array_equal(a.buckets.count, b.buckets.count)
    np.testing.assert_array_equal(a.buckets.epe_sum, b.buckets.epe_sum)
    assert a.summary()["flow"] == b.summary()["flow"]
    s = a.summary()["flow"]["bucketed"]
    assert 0.02 < s["MEAN"]["static"] < 0.08  # about E‖N(0, 0.03² I₃)‖ = 0.048 m


def _labels(pair):
    return dynamic_objects(pair)


def test_perfect_predictions_score_perfectly_and_pool_every_pair(sim_scene, tmp_path):
    """The true flow with the true moving objects as instances (the label all 0: the
    file's ``instance`` is scored when it has one): EPE 0, dynamic IoU 1, PQ 1, and the
    bucket table holds every pair's points."""
    scene = open_scene(sim_scene)
    path = tmp_path / "p.h5"
    with h5py.File(path, "w") as f:
        for pair in scene.pairs():
            g = f.create_group(str(pair.frame0.timestamp_ns))
            g.create_dataset("flow", data=pair.frame0.flow)
            g.create_dataset("label", data=np.zeros(pair.frame0.num_points, np.int32))
            g.create_dataset("instance", data=_labels(pair))
    rep = evaluate(path, scene)
    s = rep.summary()
    assert s["frames"] == len(scene) - 1 == 3
    assert s["flow"]["three_way"] == 0.0 and s["flow"]["dynamic_iou"] == 1.0
    assert s["seg"]["pq"] == 1.0 and s["seg"]["f1"] == 1.0
    region = REGION_PRESETS["opensceneflow"]
    per_pair = 0
    for pair in scene.pairs():
        f0 = pair.frame0
        m = eval_mask(f0.points, f0.ground_mask, f0.valid_flow_mask(), region)
        per_pair += int(bucket_table(f0.flow, f0.flow, pair.ego_flow(), f0.category, m,
                                     pair.dt_s).count.sum())  # fmt: skip
    assert rep.buckets.count.sum() == per_pair > 10000
    # the ego flow instead: every moving point missed, nothing predicted dynamic
    ego = _write(tmp_path / "ego.h5", scene, lambda i, p: p.ego_flow())
    e = evaluate(ego, scene).summary()
    assert e["flow"]["dynamic_iou"] == 0.0 and e["flow"]["fd"] > 0.3


def test_without_flow_labels_the_harm_is_scored_per_pair(sim_scene, tmp_path):
    scene = open_scene(sim_scene)
    bare = open_scene(strip_flow_labels(sim_scene, tmp_path / "bare.h5"))
    pred = _write(tmp_path / "p.h5", scene, lambda i, p: p.ego_flow() + [0.3, 0.0, 0.0])
    with pytest.raises(InputError, match="no pair with ground truth"):
        evaluate(pred, bare)
    s = evaluate(pred, bare, harm=HarmConfig()).summary()
    assert s["frames"] == 0 and "flow" not in s
    assert [p["pair"] for p in s["harm"]["pairs"]] == [0, 1, 2]
    pooled = s["harm"]["pooled"]
    assert pooled["pairs"] == 3 and pooled["median_m"] == pytest.approx(0.3, abs=1e-3)
    assert pooled["above"]["0.2"]["share"] == 1.0  # every point moved 0.3 m


def test_flow_labels_without_poses_say_so(sim_scene, tmp_path):
    scene = open_scene(sim_scene)
    path = tmp_path / "noposes.h5"
    with SceneWriter(path) as w:
        for i in range(len(scene)):
            w.add(dataclasses.replace(scene.frame(i), pose=None))
    pred = _write(tmp_path / "p.h5", scene, lambda i, p: p.frame0.flow)
    with pytest.raises(InputError, match="flow ground truth but poses"):
        evaluate(pred, open_scene(path), harm=HarmConfig())


def test_score_scene_pools_every_pair_and_a_pair_needs_no_categories(sim_scene):
    from semanticflow_core.eval.scoring import ego_only, score_pair, score_scene

    scene = open_scene(sim_scene)
    s = score_scene(scene, lambda p: p.frame0.flow).summary()
    assert s["frames"] == 3 and s["three_way"] == 0.0
    ego = score_scene(scene, ego_only).summary()
    assert ego["bs"] < 1e-6 and ego["fd"] > 0.3  # ego motion: static right, movers missed
    pair = scene.pair(0)
    bare = dataclasses.replace(pair, frame0=dataclasses.replace(pair.frame0, category=None))
    got, want = score_pair(bare, ego_only(pair)), score_pair(pair, ego_only(pair))
    assert got["bs"] < 1e-5 and np.isnan(got["fd"]) and not np.isnan(want["fd"])  # all background


def test_neither_flow_labels_nor_poses_says_so(sim_scene, tmp_path):
    scene = open_scene(sim_scene)
    path = tmp_path / "bare.h5"
    with SceneWriter(path) as w:
        for i in range(len(scene)):
            f = scene.frame(i)
            w.add(dataclasses.replace(f, pose=None, flow=None, flow_valid=None, category=None,
                                      instance_id=None))  # fmt: skip
    pred = _write(tmp_path / "p.h5", scene, lambda i, p: p.frame0.flow)
    with pytest.raises(InputError, match="neither flow ground truth nor poses"):
        evaluate(pred, open_scene(path), harm=HarmConfig())
