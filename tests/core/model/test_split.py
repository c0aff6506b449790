"""Instances that do not swallow their neighbours: a car passing a parked car 0.5 m away
is two objects, the mover one instance and the parked car none (it does not move)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from semanticflow_core import categories as cat
from semanticflow_core.data import open_scene
from semanticflow_core.model.instances import InstanceConfig, instances_of
from semanticflow_core.model.split import _nearest_seed, static_cut
from semanticflow_core.sim.config import SimConfig, WorldConfig
from semanticflow_core.sim.mesh import car_shape
from semanticflow_core.sim.simulate import simulate_scene, world_for
from semanticflow_core.sim.world import Actor

CHECKPOINT = Path(__file__).resolve().parents[3] / "checkpoints" / "tiny.pt"
PARKED, MOVER = 1, 2


@pytest.fixture(scope="module")
def passing(tmp_path_factory) -> Path:
    """An empty street, a parked car 6 m left of the ego's lane and a car passing it
    0.5 m away (side to side) at the ego's speed + 8 m/s (1.6 m a sweep against the
    street), 4 frames."""
    empty = WorldConfig(
        parked_cars=0, standing_pedestrians=0, straight_cars=0, turning_cars=0,
        walking_pedestrians=0, cyclists=0,
    )  # fmt: skip
    cfg = SimConfig(frames=4, seed=3, world=empty)
    world, _ = world_for(cfg)
    rng = np.random.default_rng(0)
    (m1, s1), (m2, s2) = car_shape(rng), car_shape(rng)
    vehicle = cat.INDEX["REGULAR_VEHICLE"]
    y_parked = world.ego_lane_y + 6.0
    y_mover = y_parked - (s1[1] + s2[1]) / 2 - 0.5
    parked = Actor(PARKED, vehicle, m1, s1, 14.0, y_parked, 0.0)
    mover = Actor(MOVER, vehicle, m2, s2, 13.0, y_mover, 0.0, speed=world.ego_speed + 8.0)
    out = tmp_path_factory.mktemp("passing") / "passing.h5"
    simulate_scene(cfg, out, world=dataclasses.replace(world, actors=(parked, mover)))
    return out


def _smeared(pair) -> tuple[np.ndarray, np.ndarray]:
    """Both cars foreground, and the mover's motion smeared onto the parked car, fading
    over 5 m as a network's smooth flow does: neighbouring cubes' flows differ by less
    than the grouping's 0.3 m, so they chain."""
    f0 = pair.frame0
    ego = pair.ego_flow()
    mover = f0.instance_id == MOVER
    parked = f0.instance_id == PARKED
    motion = (f0.flow[mover] - ego[mover]).mean(0)
    from scipy.spatial import cKDTree

    d = cKDTree(f0.points[mover]).query(f0.points[parked])[0]
    flow = f0.flow.copy()
    flow[parked] = ego[parked] + np.clip(1 - d / 5.0, 0, 1)[:, None] * motion
    return flow, mover | parked


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return (a & b).sum() / max((a | b).sum(), 1)


def test_the_mover_beside_a_parked_car_is_cut_free_of_it(passing):
    pair = open_scene(passing).pair(0)
    f0, pc1 = pair.frame0, pair.frame1.points
    flow, fg = _smeared(pair)
    mover, parked = f0.instance_id == MOVER, f0.instance_id == PARKED
    whole = instances_of(f0.points, flow, fg, pair.dt_s)
    # Without t+1 the smooth flow chains the two cars: one instance holds both.
    assert np.bincount(whole[mover]).argmax() == np.bincount(whole[parked]).argmax() > 0
    inst = instances_of(f0.points, flow, fg, pair.dt_s, next_frame=(pair.ego_flow(), pc1))
    k = np.bincount(inst[mover]).argmax()
    assert k > 0 and _iou(inst == k, mover) > 0.95
    assert (inst[parked] > 0).mean() < 0.02  # the parked car is no moving instance
    # Only the parked car was cut: the background stayed background.
    assert not inst[~fg].any()


def test_a_lone_mover_is_never_cut(passing):
    """No static evidence beside it: the true flow of a mover alone leaves it whole."""
    pair = open_scene(passing).pair(1)
    f0 = pair.frame0
    mover = f0.instance_id == MOVER
    cut = static_cut(
        f0.points, f0.flow, pair.ego_flow(), pair.frame1.points, mover.astype(np.int32),
        InstanceConfig(),
    )  # fmt: skip
    assert not cut.any()


def _shipped_on_passing(passing):
    """Per pair 0 and 1 of the passing-car scene: the shipped model's prediction, the
    grouping without the cut, and the mover's and the parked car's masks."""
    from semanticflow_core.model.infer import predict_pair
    from semanticflow_core.train.checkpoint import load_model

    model, tc, _ = load_model(CHECKPOINT)
    scene = open_scene(passing)
    for i in (0, 1):
        pair = scene.pair(i)
        p = predict_pair(model, pair, tc.inference_crop_m, tc.data.remove_ground)
        f0 = pair.frame0
        whole = instances_of(f0.points, p.flow, p.fg_prob > 0.5, pair.dt_s)
        yield i, p, whole, f0.instance_id == MOVER, f0.instance_id == PARKED


@pytest.mark.skipif(not CHECKPOINT.exists(), reason="no shipped checkpoints/tiny.pt")
def test_the_shipped_model_gives_the_passing_car_its_own_instance(passing):
    """The real failure: tiny.pt gives the parked car 0.5-1.1 m of the mover's motion and
    its foreground, and without the cut both cars are one instance. Pairs 0 and 1; in
    pair 2 the parked car shows mostly its long side, which slides along itself under
    any motion along the street, and its ends hold too few points to cut it
    (docs/experiments/2026-12-24-split.md)."""
    for i, p, whole, mover, parked in _shipped_on_passing(passing):
        k = np.bincount(whole[mover]).argmax()
        assert (whole[parked] == k).mean() > 0.5, i  # merged without the cut
        k = np.bincount(p.instance[mover]).argmax()
        assert k > 0 and _iou(p.instance == k, mover) > 0.9, i
        assert not (p.instance[parked] == k).any(), i  # the mover swallows none of it
        assert p.cut[parked].mean() > 0.5 and not p.cut[mover].any(), i


@pytest.mark.skipif(not CHECKPOINT.exists(), reason="no shipped checkpoints/tiny.pt")
def test_the_shipped_model_calls_no_part_of_the_parked_car_moving(passing):
    """The distilled tiny.pt smears more of the mover's motion onto the parked car than
    tiny_teacher.pt did (median 0.97 m in pair 1): its far end, given less, is an
    instance of its own (73-81 of 347 points, by checkpoint) whose static evidence holds
    fewer points than a seed's 45 alone; grouped with the cut part's evidence across
    instances (``split_still``) it is cut too. Refined, the cut piece is fitted on its
    own, and its fit stands it still."""
    from semanticflow_core.model.infer import refined_flow
    from semanticflow_core.model.refine import RefineConfig

    scene = open_scene(passing)
    for i, p, _, _, parked in _shipped_on_passing(passing):
        assert not (p.instance[parked] > 0).any(), i
        ego = scene.pair(i).ego_flow()
        refined = refined_flow(scene.pair(i), p, RefineConfig())
        assert np.median(np.linalg.norm(p.flow - ego, axis=1)[p.cut]) > 0.5, i
        assert np.median(np.linalg.norm(refined - ego, axis=1)[p.cut]) < 0.1, i


def test_an_instance_t1_shows_still_is_cut_though_nothing_in_it_moves():
    """A parked car's side and rear given 0.8 m along its length: the side slides along
    itself (no evidence), the rear lands 0.6-0.8 m off t+1 where standing still fits it.
    No cube moves, so without ``split_still`` the instance stays for the gate to judge;
    with it, the cubes its static seeds reach along the surface leave the foreground: all
    but the corner's, whose centres lie 0.62 m from the nearest seeds' (over the 0.6 m
    surface link)."""
    pc0 = _box_faces(0.0)
    pc1 = _box_faces(0.0) + np.float32([0.0, 0.0, 0.01])
    flow = np.tile(np.float32([0.8, 0.0, 0.0]), (len(pc0), 1))
    ego = np.zeros_like(flow)
    one = np.ones(len(pc0), np.int32)
    on = static_cut(pc0, flow, ego, pc1, one, InstanceConfig())
    assert on.mean() > 0.8
    assert (pc0[~on][:, :2] < 0.5).all()  # the corner cubes only
    off = static_cut(pc0, flow, ego, pc1, one, InstanceConfig(split_still=False))
    assert not off.any()
    # a mover given its true motion holds no static evidence, with or without
    moved = _box_faces(0.8) + np.float32([0.0, 0.0, 0.01])
    assert not static_cut(pc0, flow, ego, moved, one, InstanceConfig()).any()


def test_cubes_go_with_the_seed_nearest_along_the_surface():
    """Two rows of cubes 0.7 m apart (two cars' sides): the top row's only seed is static
    at its far end, the bottom row's moving. Straight-line nearest would give the top
    row's left cubes to the moving seed 0.7 m below; the path along the row does not."""
    top = np.c_[np.arange(6) * 0.5, np.full(6, 0.7), np.zeros(6)]
    bottom = np.c_[np.arange(6) * 0.5, np.zeros(6), np.zeros(6)]
    seed = np.zeros(12, np.int8)
    seed[5] = -1  # the top row's right end: static
    seed[6] = 1  # the bottom row's left end: moving
    side = _nearest_seed(np.vstack([top, bottom]), seed, 0.6)
    np.testing.assert_array_equal(side, [-1] * 6 + [1] * 6)
    alone = np.vstack([top, bottom, [[10.0, 10.0, 0.0]]])
    assert _nearest_seed(alone, np.r_[seed, 0], 0.6)[-1] == 0  # no seed reaches it


def _box_faces(x0: float, step: float = 0.05) -> np.ndarray:
    """A car's visible long side (y = 0) and rear (x = x0), 4.5 × 1.8 m, 1.2 m tall."""
    xs, ys, zs = np.arange(0, 4.5, step), np.arange(0, 1.8, step), np.arange(0.3, 1.5, step)
    side = np.array([(x0 + x, 0.0, z) for x in xs for z in zs])
    rear = np.array([(x0, y, z) for y in ys for z in zs])
    return np.vstack([side, rear]).astype(np.float32)


def test_a_heading_error_on_a_long_side_is_no_static_evidence():
    """The validation failure: a turning car 0.6 m a sweep, its heading off by 16°. On its
    long side, which slides along itself, standing still explains t+1 (0 m) better than
    the prediction (0.17 m off the side): without the turned motions that is a static
    seed, and the car was cut in two."""
    import semanticflow_core.model.split as split

    pc0 = _box_faces(0.0)
    pc1 = _box_faces(0.6) + np.float32([0.0, 0.0, 0.01])  # resampled a little off
    turn = np.radians(16.0)
    flow = np.tile(np.float32([0.6 * np.cos(turn), 0.6 * np.sin(turn), 0.0]), (len(pc0), 1))
    ego = np.zeros_like(flow)
    one = np.ones(len(pc0), np.int32)
    assert not static_cut(pc0, flow, ego, pc1, one, InstanceConfig()).any()
    saved = split.TURNS_DEG
    try:
        split.TURNS_DEG = (0.0,)  # the prediction alone: the side reads as standing still
        assert static_cut(pc0, flow, ego, pc1, one, InstanceConfig()).mean() > 0.5
    finally:
        split.TURNS_DEG = saved
