"""Rigid refinement: a noisy predicted flow of a rigid object is replaced by the exact
motion; static instances and the background keep the network's flow."""

import numpy as np

from semanticflow_core.geometry import make_se3, rot_zyx
from semanticflow_core.model.refine import RefineConfig, refine_rigid
from semanticflow_core.rigid import RigidSearchConfig, kabsch


def _car(rng, n=400):
    """Points on the faces of a 4 x 2 x 1.5 m box at x = 10."""
    u = rng.uniform(-1, 1, (n, 3)) * [2.0, 1.0, 0.75]
    face = rng.integers(0, 3, n)
    u[np.arange(n), face] = np.sign(u[np.arange(n), face]) * np.array([2.0, 1.0, 0.75])[face]
    return u + [10.0, 0.0, 0.75]


def test_kabsch_recovers_a_motion():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(50, 3))
    T = make_se3(rot_zyx(0.3, 0.05, -0.02), np.array([1.0, -2.0, 0.1]))
    np.testing.assert_allclose(kabsch(src, src @ T[:3, :3].T + T[:3, 3]), T, atol=1e-9)


def test_noisy_moving_instance_is_snapped_to_its_rigid_motion():
    rng = np.random.default_rng(1)
    car, wall = (
        _car(rng),
        np.c_[rng.uniform(0, 20, (300, 1)), np.full((300, 1), 8.0), rng.uniform(0, 3, (300, 1))],
    )
    pc0 = np.concatenate([car, wall])
    T = make_se3(rot_zyx(0.04, 0, 0), np.array([1.2, 0.1, 0.0]))  # 12 m/s, turning
    true = np.concatenate([car @ T[:3, :3].T + T[:3, 3] - car, np.zeros((300, 3))])
    pc1 = pc0 + true  # every point seen again (no sampling noise)
    label = np.r_[np.full(400, 3), np.full(300, 5)]
    noisy = true + rng.normal(0, 0.08, true.shape) + [0.1, 0.0, 0.0] * (label == 3)[:, None]
    noisy[label == 5] = rng.normal(0, 0.01, (300, 3))  # the wall: barely moving, kept
    out = refine_rigid(
        pc0.astype(np.float32),
        pc1.astype(np.float32),
        noisy.astype(np.float32),
        label,
        np.zeros_like(noisy),
    )
    assert out.refined.tolist() == [3]
    car_err = np.linalg.norm(out.flow[label == 3] - true[label == 3], axis=1)
    raw_err = np.linalg.norm(noisy[label == 3] - true[label == 3], axis=1)
    assert car_err.max() < 1e-3 < 0.1 < raw_err.mean()
    np.testing.assert_array_equal(out.flow[label == 5], noisy[label == 5].astype(np.float32))
    # A fit that cannot hold (every correspondence beyond 1 cm) is refused.
    strict = RefineConfig(search=RigidSearchConfig(max_corr_m=0.01, min_fitness=0.9))
    pc1_noisy = pc1 + rng.normal(0, 0.05, pc1.shape)
    out = refine_rigid(pc0, pc1_noisy, noisy, label, np.zeros_like(noisy), cfg=strict)
    assert out.refined.size == 0


def _resampled_car(rng, shift_x: float, n: int = 600) -> np.ndarray:
    """Another sampling of the car's faces (as a second sweep sees it), moved by shift_x."""
    return _car(rng, n) + [shift_x, 0.0, 0.0]


def test_half_the_motion_is_refined_to_the_whole_1p5_m():
    """Issue 36, item 4: a car moving 1.5 m a sweep along its length, given 0.75 m by the
    network. Nothing caps the change (the old refinement refused anything 0.5 m from the
    network's flow), and the parked car beside it is not taken for it."""
    rng = np.random.default_rng(2)
    car0, car1 = _car(rng, 600), _resampled_car(rng, 1.5)
    wall = np.c_[rng.uniform(0, 20, (400, 1)), np.full((400, 1), 6.0), rng.uniform(0, 3, (400, 1))]
    parked = _car(rng, 400) + [0.0, -3.5, 0.0]  # a parked car beside it, 1.5 m off its side
    pc0 = np.concatenate([car0, wall, parked]).astype(np.float32)
    pc1 = np.concatenate([car1, wall + rng.normal(0, 0.01, wall.shape), parked]).astype(np.float32)
    label = np.r_[np.full(600, 1), np.zeros(400, int), np.full(400, 2)]
    flow = np.zeros((len(pc0), 3), np.float32)
    flow[label == 1] = [0.75, 0.0, 0.0]  # half the true motion
    out = refine_rigid(pc0, pc1, flow, label, np.zeros_like(flow))
    assert out.refined.tolist() == [1]  # the parked car (instance 2) does not move
    err = np.linalg.norm(out.flow[label == 1] - [1.5, 0.0, 0.0], axis=1)
    assert err.max() < 0.05
    np.testing.assert_array_equal(out.flow[label != 1], flow[label != 1])


def test_a_fit_far_from_the_networks_motion_is_refused():
    """The plausibility rule: a fit may scale the network's motion, not jump. The same
    car moved 3 m while the network says 0.2 m: 3 m is beyond 0.3 + 1.5 × 0.2 m, so the
    network's flow stays (it would take a neighbour 3 m away for the car); with the rule
    relaxed the fit is taken."""
    rng = np.random.default_rng(5)
    car0, car1 = _car(rng, 600), _resampled_car(rng, 3.0)
    pc0, pc1 = car0.astype(np.float32), car1.astype(np.float32)
    label = np.ones(600, int)
    flow = np.zeros((600, 3), np.float32)
    flow[:, 0] = 0.2
    out = refine_rigid(pc0, pc1, flow, label, np.zeros_like(flow))
    assert out.refined.size == 0
    np.testing.assert_array_equal(out.flow, flow)
    loose = refine_rigid(pc0, pc1, flow, label, np.zeros_like(flow),
                         cfg=RefineConfig(max_change_ratio=20.0))  # fmt: skip
    assert loose.refined.tolist() == [1]
    assert np.abs(loose.flow[:, 0] - 3.0).max() < 0.05
