"""Slow movers' cluster targets over several frames (losses/slow_targets.py): known
velocities recovered from frames a single fit cannot separate from noise."""

import numpy as np
import pytest

from semanticflow_core.geometry import transform_points
from semanticflow_core.losses.slow_targets import (
    OtherFrame,
    SlowTargetConfig,
    cluster_velocity,
    slow_cluster_targets,
    to_frame_t,
    walking,
)
from semanticflow_core.rigid import translation


def _walker(rng, n=60, at=(5.0, 2.0)):
    """Points on a 0.5 m wide, 1.7 m tall upright cylinder (a pedestrian's size)."""
    a = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0.1, 1.7, n)
    return np.c_[at[0] + 0.25 * np.cos(a), at[1] + 0.25 * np.sin(a), z]


def _wall(rng, n=400):
    """Static clutter: a wall 3 m behind the walker, seen in every frame."""
    return np.c_[rng.uniform(3, 8, n), np.full(n, 5.0), rng.uniform(0, 2.5, n)]


def _frames(rng, v, ks, noise=0.01):
    """Frame t+k in t's coordinates: the walker resampled and moved by k·v, the wall."""
    out = []
    for k in ks:
        w = _walker(rng) + k * np.asarray(v) + rng.normal(0, noise, (60, 3))
        pts = np.r_[w, _wall(rng)]
        out.append(OtherFrame(k, pts, np.r_[np.ones(60, bool), np.zeros(400, bool)]))
    return out


def test_frames_are_brought_into_t_by_the_chained_ego_motions():
    # The sensor drives +1 m along x a sweep: a static point's x falls by 1 m each frame.
    egos = [translation(np.array([-1.0, 0, 0]))] * 4
    np.testing.assert_allclose(to_frame_t(egos, 0, 2)[:3, 3], [2.0, 0, 0])
    np.testing.assert_allclose(to_frame_t(egos, 2, 0)[:3, 3], [-2.0, 0, 0])
    np.testing.assert_allclose(to_frame_t(egos, 1, 1), np.eye(4))
    p2 = np.array([[8.0, 1.0, 0.5]])  # a point seen from frame 2 ...
    assert transform_points(to_frame_t(egos, 0, 2), p2)[0, 0] == pytest.approx(10.0)


def test_a_walkers_velocity_from_nine_frames_though_its_t1_fit_was_wrong():
    rng = np.random.default_rng(0)
    v = np.array([0.13, -0.02, 0.0])  # 1.3 m/s at 10 Hz
    src = _walker(rng)
    others = _frames(rng, v, [-4, -3, -2, -1, 1, 2, 3, 4])
    # the t+1 target said 0.8 m: the fits start there too, and the slope ignores it
    got = cluster_velocity(src, others, np.array([0.8, 0.0, 0.0]), SlowTargetConfig())
    assert got is not None
    np.testing.assert_allclose(got[:2], v[:2], atol=0.02)


def test_fits_that_do_not_lie_on_one_line_give_no_velocity():
    rng = np.random.default_rng(1)
    src = _walker(rng)
    # the "same" object jumps about: +0.3, -0.2, +0.25 m ... no constant velocity
    others = []
    for k, jump in zip([1, 2, 3, 4], [0.3, -0.2, 0.25, -0.25], strict=True):
        others += _frames(rng, np.array([jump / k, 0.0, 0.0]), [k])
    assert cluster_velocity(src, others, np.zeros(3), SlowTargetConfig()) is None
    # and too few frames hold no line at all
    two = _frames(rng, np.array([0.13, 0, 0]), [1, 2])
    assert cluster_velocity(src, two, np.zeros(3), SlowTargetConfig()) is None


def test_slow_clusters_get_the_slope_fast_large_ones_keep_their_fit():
    rng = np.random.default_rng(2)
    ego = translation(np.array([-0.5, 0.0, 0.0]))
    walker = _walker(rng)
    parked = _walker(rng, at=(-6.0, -3.0))  # a static object ψ called dynamic
    car = np.c_[rng.uniform(10, 14, 500), rng.uniform(-4, -2, 500), rng.uniform(0.2, 1.5, 500)]
    pc0 = np.r_[walker, parked, car]
    cluster0 = np.r_[np.full(60, 1), np.full(60, 2), np.full(500, 3)].astype(np.int32)
    ego_flow = transform_points(ego, pc0) - pc0
    target = ego_flow.copy()
    target[:60] += [0.4, 0.1, 0.0]  # a noisy t+1 fit of a 0.13 m walker
    target[60:120] += [0.3, 0.0, 0.0]  # and of a parked object
    target[120:] += [1.5, 0.0, 0.0]  # a fast car's (good) fit
    has = np.ones(len(pc0), bool)
    v = np.array([0.13, 0.0, 0.0])
    others = []
    for k in [-4, -3, -2, -1, 1, 2, 3, 4]:
        w = _walker(rng) + k * v
        pk = _walker(rng, at=(-6.0, -3.0))
        ck = car + [1.5 * k, 0, 0]  # larger than max_points and fast: never measured
        others.append(OtherFrame(k, np.r_[w, pk, ck], np.ones(620, bool)))
    out, velocity = slow_cluster_targets(pc0, ego, cluster0, target, has, others)
    np.testing.assert_allclose(velocity[:60], np.tile(v, (60, 1)), atol=0.03)
    assert np.abs(velocity[60:120]).max() < 0.03  # measured, and still
    assert not velocity[120:].any()  # never measured
    assert walking(velocity).tolist() == [True] * 60 + [False] * (len(pc0) - 60)
    want_walker = transform_points(ego, walker + v) - walker
    np.testing.assert_allclose(out[:60], want_walker, atol=0.03)
    np.testing.assert_allclose(out[60:120], ego_flow[60:120], atol=0.03)  # still: ego flow
    np.testing.assert_allclose(out[120:], target[120:], atol=1e-5)  # kept (as float32)


def test_a_walker_psi_missed_is_discovered_and_still_objects_are_not():
    from semanticflow_core.coarse.config import ClusterConfig
    from semanticflow_core.losses.slow_targets import discover_slow_movers

    rng = np.random.default_rng(3)
    v = np.array([0.0, 0.12, 0.0])
    walker = _walker(rng, at=(6.0, -2.0))
    pole = _walker(rng, at=(-5.0, 4.0))  # the same size, standing still
    car = np.c_[rng.uniform(10, 14, 300), rng.uniform(3, 5, 300), rng.uniform(0.2, 1.5, 300)]
    mover = np.c_[rng.uniform(-12, -11, 40), rng.uniform(-6, -5, 40), rng.uniform(0, 1, 40)]
    pc0 = np.r_[walker, pole, car, mover]
    dyn0 = np.r_[np.zeros(60 + 60 + 300, bool), np.ones(40, bool)]  # ψ has one mover
    cluster0 = np.r_[np.zeros(420, np.int32), np.full(40, 1, np.int32)]
    others = []
    for k in [-4, -3, -2, -1, 1, 2, 3, 4]:
        w = _walker(rng, at=(6.0, -2.0)) + k * v
        p = _walker(rng, at=(-5.0, 4.0))
        c = car + [0.3 * k, 0, 0]  # a car creeping at 0.3 m a sweep: too large to be taken
        others.append(OtherFrame(k, np.r_[w, p, c, mover], np.zeros(460, bool)))
    dyn, clusters, vel = discover_slow_movers(pc0, dyn0, cluster0, others, ClusterConfig())
    assert dyn[:60].all() and (clusters[:60] == 2).all()  # a new id after ψ's last
    np.testing.assert_allclose(vel[:60].mean(0)[:2], v[:2], atol=0.02)
    assert not dyn[60:420].any() and not clusters[60:420].any()
    # Raised 2 m, the same walker is a tree's crown swaying, not a person: not taken;
    # nor is one seen over less than 0.6 m of its height (a branch, a kerb's edge).
    for lift, squash in ((2.0, 1.0), (0.0, 0.3)):
        moved = [
            OtherFrame(o.k, o.points * [1, 1, squash] + [0, 0, lift], o.dynamic) for o in others
        ]
        pc = pc0 * [1, 1, squash] + [0, 0, lift]
        d, _, _ = discover_slow_movers(pc, dyn0, cluster0, moved, ClusterConfig())
        assert not d[:60].any()
    # measured from the frame's ground height, the raised walker stands again
    up = [OtherFrame(o.k, o.points + [0, 0, 2.0], o.dynamic) for o in others]
    d, _, _ = discover_slow_movers(pc0 + [0, 0, 2.0], dyn0, cluster0, up, ClusterConfig(), 2.0)
    assert d[:60].all()
    np.testing.assert_array_equal(dyn[420:], dyn0[420:])  # ψ's own cluster is kept as it was
    np.testing.assert_array_equal(clusters[420:], cluster0[420:])


def test_a_wall_sliding_along_itself_is_no_walker_though_a_person_is():
    from semanticflow_core.losses.slow_targets import DiscoverConfig, slides_along_itself

    rng = np.random.default_rng(4)
    wall = np.c_[rng.uniform(0, 1.1, 60), rng.uniform(0, 0.2, 60), rng.uniform(0, 1.5, 60)]
    along, across = np.array([0.2, 0.0, 0.0]), np.array([0.0, 0.2, 0.0])
    find = DiscoverConfig(slide_aspect=3.0)
    assert slides_along_itself(wall, along, find)  # 1.1 m by 0.2 m, moving along x
    assert not slides_along_itself(wall, across, find)  # moving off itself: measured
    diag = np.array([0.14, 0.14, 0.0])  # 45° off its long side: |cos| 0.71 < 0.8
    assert not slides_along_itself(wall, diag, find)
    assert not slides_along_itself(_walker(rng), along, find)  # round: a person
    assert not slides_along_itself(wall, along, DiscoverConfig())  # off by default
