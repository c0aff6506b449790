"""The do-no-harm gate: ΔF kept only where the network calls a point moving."""

import numpy as np
import pytest

from semanticflow_core.errors import InputError
from semanticflow_core.model.gate import GateConfig, gate_keep, gated


def test_the_gate_keeps_the_residual_only_where_asked():
    ego = np.tile(np.float32([1.0, 0.0, 0.0]), (5, 1))
    flow = ego + np.float32([[0, 0.3, 0], [0, 0.2, 0], [0, 0.1, 0], [0, 0.4, 0], [0, 0.5, 0]])
    fg = np.float32([0.9, 0.6, 0.4, 0.1, 0.55])
    inst = np.int32([1, 0, 0, 0, 2])
    keep = gate_keep(fg, inst, GateConfig(mode="foreground", fg_prob=0.5))
    assert keep.tolist() == [True, True, False, False, True]
    out = gated(flow, ego, keep)
    # dropped points get exactly the ego flow, kept ones their own flow
    np.testing.assert_array_equal(out[[2, 3]], ego[[2, 3]])
    np.testing.assert_array_equal(out[[0, 1, 4]], flow[[0, 1, 4]])
    assert gate_keep(fg, inst, GateConfig(mode="instance")).tolist() == [1, 0, 0, 0, 1]
    assert gate_keep(fg, inst, GateConfig()).all()  # off: the raw flow
    with pytest.raises(InputError):
        GateConfig(mode="sometimes")


def _box(x0, n=400, seed=0):
    """Points on the surface of a 4 × 2 × 1.5 m car-sized box starting at x = x0."""
    rng = np.random.default_rng(seed)
    p = rng.uniform([0, 0, 0], [4, 2, 1.5], (n, 3))
    face = rng.integers(0, 3, n)  # snap each point onto a face: sides, ends, roof
    p[face == 0, 1] = rng.choice([0.0, 2.0], (face == 0).sum())
    p[face == 1, 0] = rng.choice([0.0, 4.0], (face == 1).sum())
    p[face == 2, 2] = 1.5
    return (p + [x0, 0, 0]).astype(np.float32)


def test_the_verified_gate_drops_a_parked_car_and_keeps_a_moving_one():
    # t: a parked box at x = 0 and a box at x = 10 that drives 1 m along its length
    # (its sides still touch its old place, only its ends tell); ego motion is zero
    parked0, mover0 = _box(0.0, seed=1), _box(10.0, seed=2)
    pc0 = np.vstack([parked0, mover0])
    pc1 = np.vstack([_box(0.0, seed=3), _box(11.0, seed=4)])  # new samples at t+1
    ego = np.zeros_like(pc0)
    flow = np.zeros_like(pc0)
    flow[:400, 0] = -0.55  # the network moves the parked car
    flow[400:, 0] = 1.0  # and the mover by its true motion
    inst = np.repeat(np.int32([1, 2]), 400)
    fg = np.ones(800, np.float32)
    cfg = GateConfig(mode="verified")
    keep = gate_keep(fg, inst, cfg, (pc0, flow, ego, pc1))
    assert not keep[:400].any() and keep[400:].all()
    out = gated(flow, ego, keep)
    np.testing.assert_array_equal(out[:400], 0.0)  # the parked car stands still again
    np.testing.assert_array_equal(out[400:], flow[400:])
    with pytest.raises(ValueError, match="needs"):  # it cannot judge without t+1
        gate_keep(fg, inst, cfg)
