"""The rigid cluster targets: a turning car's exact flow where SeFlow's one translation is
wrong, a cluster that did not move kept still, and the choice reaching the loss."""

import numpy as np
import torch

from semanticflow_core.geometry import rot_zyx
from semanticflow_core.losses.config import LossConfig
from semanticflow_core.losses.rigid_targets import rigid_cluster_targets
from semanticflow_core.losses.seflow import cluster_targets
from semanticflow_core.losses.terms import LossInputs, loss_terms


def _box_surface(rng, n, size, centre):
    """``n`` points on the faces of an axis-aligned box (a car's sampled hull)."""
    p = rng.uniform(-0.5, 0.5, size=(n, 3))
    face = rng.integers(0, 3, n)
    p[np.arange(n), face] = np.sign(p[np.arange(n), face]) * 0.5
    return (p * size + centre).astype(np.float32)


def _scene():
    rng = np.random.default_rng(3)
    car = _box_surface(rng, 600, np.array([4.5, 1.9, 1.5]), np.array([10.0, 4.0, 0.8]))
    wall = _box_surface(rng, 600, np.array([30.0, 0.3, 3.0]), np.array([10.0, 12.0, 1.5]))
    # the car turns 6° about its centre and drives 1.2 m along its heading
    T = np.eye(4)
    T[:3, :3] = rot_zyx(np.deg2rad(6.0), 0.0, 0.0)
    centre = car.mean(0)
    T[:3, 3] = centre - T[:3, :3] @ centre + [1.2, 0.1, 0.0]
    car1 = car @ T[:3, :3].T.astype(np.float32) + T[:3, 3].astype(np.float32)
    pc0 = np.concatenate([car, wall])
    pc1 = np.concatenate([car1, wall])
    true = np.concatenate([car1 - car, np.zeros_like(wall)])
    cluster0 = np.concatenate([np.ones(600, np.int64), np.zeros(600, np.int64)])
    dyn1 = np.concatenate([np.ones(600, bool), np.zeros(600, bool)])
    return pc0, pc1, true, cluster0, dyn1


def test_a_turning_car_gets_its_rigid_flow_where_seflow_gets_one_translation():
    pc0, pc1, true, cluster0, dyn1 = _scene()
    ego = np.zeros_like(pc0)
    target, has = rigid_cluster_targets(pc0, ego, pc1, cluster0, dyn1)
    assert has[:600].all() and not has[600:].any()
    err = np.linalg.norm(target[:600] - true[:600], axis=1)
    assert err.max() < 0.02  # exact correspondences: ICP lands on the true motion
    t = torch.from_numpy
    seflow, _ = cluster_targets(t(pc0), t(ego), t(pc1), t(cluster0), t(dyn1))
    # one translation for the whole car: its ends move 0.24 m apart across the turn
    assert np.linalg.norm(seflow.numpy()[:600] - true[:600], axis=1).mean() > 0.1


def test_a_cluster_that_did_not_move_is_kept_still():
    pc0, _, _, cluster0, dyn1 = _scene()
    # ψ called the parked car dynamic; t+1 shows it where it was (and the wall)
    target, has = rigid_cluster_targets(pc0, np.zeros_like(pc0), pc0.copy(), cluster0, dyn1)
    assert has[:600].all()
    assert np.abs(target[:600]).max() < 1e-3


def test_the_ego_flow_is_honoured_and_a_cluster_far_from_t1_keeps_seflows_target():
    pc0, pc1, true, cluster0, dyn1 = _scene()
    # the ego moves 2 m along x: t+1's points are seen 2 m back, the ego flow is −2 m
    ego = np.tile(np.float32([-2.0, 0.0, 0.0]), (len(pc0), 1))
    shifted = np.asarray(pc1 - [2.0, 0.0, 0.0], np.float32)
    target, _ = rigid_cluster_targets(pc0, ego, shifted, cluster0, dyn1)
    np.testing.assert_allclose(target[:600], true[:600] + ego[:600], atol=0.02)
    # nothing of t+1 within search_m: no fit, so the target stays SeFlow's
    far = np.asarray(pc1 + [0.0, 100.0, 0.0], np.float32)
    target, has = rigid_cluster_targets(pc0, np.zeros_like(pc0), far, cluster0, dyn1)
    t = torch.from_numpy
    seflow, seflow_has = cluster_targets(t(pc0), t(ego) * 0, t(far), t(cluster0), t(dyn1))
    assert has.tolist() == seflow_has.tolist() and has[:600].all()
    np.testing.assert_array_equal(target, seflow.numpy())
    assert target[0, 1] > 90  # SeFlow's nearest neighbour, however far


def test_loss_config_chooses_the_targets_the_cluster_loss_uses():
    pc0, pc1, true, cluster0, dyn1 = _scene()
    t = torch.from_numpy
    x = LossInputs(
        t(pc0), t(pc1), torch.zeros_like(t(pc0)), t(dyn1), t(dyn1), t(cluster0)
    )  # no cached targets: the loss computes them as the config says
    flow = t(true)
    logits = torch.zeros(len(pc0), 4)
    rigid = loss_terms(x, flow, logits, LossConfig(cluster_target="rigid"))["cluster"]
    seflow = loss_terms(x, flow, logits, LossConfig())["cluster"]
    assert rigid.value.item() < 0.02 < 0.1 < seflow.value.item()
