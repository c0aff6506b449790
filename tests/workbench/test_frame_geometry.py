"""The one rule both viewers place a frame by (workbench/frame_geometry.py)."""

from types import SimpleNamespace

import numpy as np

from workbench import palette
from workbench.frame_geometry import EPE_MAX_M, display_motion, motion_vectors


def _shift(x: float) -> np.ndarray:
    m = np.eye(4)
    m[0, 3] = x
    return m


def _state(gt, coarse, model):
    pred = None if model is None else SimpleNamespace(ego_motion=model)
    return SimpleNamespace(
        pair=SimpleNamespace(ego_motion=gt), labels=SimpleNamespace(ego_motion=coarse),
        prediction=pred,
    )  # fmt: skip


def test_the_display_motion_falls_back_truth_then_coarse_then_model():
    gt, coarse, model = _shift(1.0), _shift(2.0), _shift(3.0)
    cases = [
        ((gt, coarse, model), 1.0, "ground truth / poses"),
        ((None, coarse, model), 2.0, "estimated (coarse ICP)"),
        ((None, None, model), 3.0, "estimated (the model's)"),
        ((None, None, None), 0.0, "none (identity)"),
    ]
    for args, x, source in cases:
        motion, got = display_motion(_state(*args))
        assert motion[0, 3] == x and got == source


def test_motion_vectors_remove_the_ego_motion():
    # The ego drives 1 m forward: a static point's flow is the ego's 1 m, and its arrow
    # is empty; a car with 3 m of flow moves 2 m in the world.
    p = np.array([[5.0, 0.0, 0.0], [10.0, 2.0, 0.0]])
    flow = np.array([[1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    v = motion_vectors(p, flow, _shift(1.0))
    np.testing.assert_allclose(v, [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]], atol=1e-6)


def test_the_epe_scale_saturates_at_one_value_for_every_viewer():
    c = palette.epe_colours(np.array([0.0, EPE_MAX_M, 10 * EPE_MAX_M]))
    np.testing.assert_array_equal(c[1], c[2])  # the top of the scale, not per-frame
    assert not np.array_equal(c[0], c[1])
