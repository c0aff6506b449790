"""The multi-start rigid fit shared by the rigid targets, the refinement and the motion
score: known answers on boxes and walls."""

import numpy as np
import pytest

from semanticflow_core.rigid import (
    best_fit,
    kabsch,
    moving_points1,
    object_centroid_starts,
    shifted,
    translation,
)


def _box(rng, n, size=(4.5, 1.8, 1.5), at=(10.0, 0.0, 0.75)):
    """Points on the faces of a box (a car), sampled afresh each call (a new sweep)."""
    half = np.array(size) / 2
    u = rng.uniform(-1, 1, (n, 3)) * half
    face = rng.integers(0, 3, n)
    u[np.arange(n), face] = np.sign(u[np.arange(n), face]) * half[face]
    return u + at


def test_the_centroid_start_finds_a_motion_icp_from_half_of_it_cannot():
    """A car moving 1.5 m along its length, started from 0.75 m: point-to-point ICP slides
    along its sides and stays short; the shift onto the t+1 object holding moving points
    (those no point of t explains) starts it at the motion."""
    rng = np.random.default_rng(0)
    src, dst = _box(rng, 800), _box(rng, 800) + [1.5, 0, 0]
    half = best_fit(src, dst, [translation(np.array([0.75, 0, 0]))], 0.3, 30, 0.3)
    assert abs(half.transform[0, 3] - 1.5) > 0.3
    moving = moving_points1(src, dst, 0.3)
    assert 0.1 < moving.mean() < 0.6  # the front part only
    (shift,) = object_centroid_starts(src, dst, moving, 0.8, 10)
    assert shift == pytest.approx([1.5, 0, 0], abs=0.15)
    fit = best_fit(src, dst, [translation(np.array([0.75, 0, 0])), shift], 0.3, 30, 0.5)
    assert fit.start == 1 and fit.transform[:3, 3] == pytest.approx([1.5, 0, 0], abs=0.05)


def test_one_start_per_nearby_object_nearest_first():
    rng = np.random.default_rng(1)
    src = _box(rng, 400)
    dst = np.concatenate([_box(rng, 400) + [1.0, 0, 0], _box(rng, 400) + [0, 4.0, 0]])
    shifts = object_centroid_starts(src, dst, np.ones(len(dst), bool), 0.8, 10)
    assert len(shifts) == 2
    assert shifts[0] == pytest.approx([1.0, 0, 0], abs=0.15)
    assert shifts[1] == pytest.approx([0, 4.0, 0], abs=0.15)
    assert object_centroid_starts(src, dst, np.zeros(len(dst), bool), 0.8, 10) == []


def test_a_wall_keeps_the_first_start_and_the_polish_does_not_slide_it():
    """A wall fits itself shifted along its length as well as unshifted: the tie keeps
    the first start (no motion), and the point-to-plane polish, free to slide along a
    plane, may not move it by the correspondence distance."""
    rng = np.random.default_rng(2)
    wall = lambda n: np.c_[rng.uniform(0, 30, n), np.full(n, 5.0), rng.uniform(0, 3, n)]  # noqa: E731
    src, dst = wall(3000), wall(3000)
    fit = best_fit(src, dst, [np.eye(4), translation(np.array([2.0, 0, 0]))], 0.3, 30, 0.5, True)
    assert fit.start == 0 and np.abs(fit.transform[:3, 3]).max() < 0.3


def test_polish_lands_a_resampled_car_closer_than_point_to_point():
    rng = np.random.default_rng(3)
    src = _box(rng, 300)
    dst = _box(rng, 300) + [0.8, 0.1, 0.0]
    true = src + [0.8, 0.1, 0.0]
    start = [translation(np.array([0.6, 0.0, 0.0]))]
    p2p = best_fit(src, dst, start, 0.3, 30, 0.3)
    plane = best_fit(src, dst, start, 0.3, 30, 0.3, polish=True)
    err = lambda f: np.linalg.norm(f.apply(src) - true, axis=1).mean()  # noqa: E731
    assert err(plane) < 0.05 and err(plane) <= err(p2p)


def test_kabsch_and_shifted_compose():
    rng = np.random.default_rng(4)
    src = rng.normal(size=(30, 3))
    c, s = np.cos(0.2), np.sin(0.2)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    T = kabsch(src, src @ R.T + [1.0, 2.0, 0.0])
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-9)
    moved = shifted(T, np.array([0.5, 0, 0]))
    np.testing.assert_allclose(moved[:3, 3], T[:3, 3] + [0.5, 0, 0])
    np.testing.assert_allclose(moved[:3, :3], R, atol=1e-9)
