"""How both viewers (Rerun and Viser) place a frame: one rule, one module.

Everything is drawn in frame t's ego coordinates. One ego motion t -> t+1 is chosen per
frame (:func:`display_motion`), and every layer of the frame uses it:

1. the ground truth's (the scene's poses), when the scene has it;
2. else the coarse stage's ICP estimate;
3. else the model's own estimate (``prediction.ego_motion``);
4. else the identity.

t+1's points are moved into t's coordinates by its inverse, so static structure
overlaps; an arrow of a point p with flow F ends at ``inv(ego) · (p + F)`` (predicted,
ground-truth and GRU-iteration arrows alike). With the true ego motion a static point
carries an arrow only where the flow is wrong, which is what a reviewer looks for.
The EPE colour scale is :data:`EPE_MAX_M` in both viewers (``palette.epe_colours``), and
``‖F − F_ego‖`` (``FrameState.residual``) is on the same map up to :data:`RESIDUAL_MAX_M`
(``palette.residual_colours``).
"""

from __future__ import annotations

import numpy as np

from semanticflow_core.geometry import inv_se3, transform_points
from semanticflow_core.inspect import FrameState

#: EPE (m) at the top of the colour scale, in every viewer.
EPE_MAX_M = 0.5
#: ‖F − F_ego‖ (m) at the top of its colour scale: 0.3 m a pair (3 m/s at 10 Hz) is flow no
#: static point should carry, so anything that bright is invented motion or a mover.
RESIDUAL_MAX_M = 0.3
# The A/B delta (B's EPE − A's) saturates at ±0.25 m, half the EPE scale: already large.
DELTA_MAX_M = 0.25


def display_motion(state: FrameState) -> tuple[np.ndarray, str]:
    """(4, 4) ego motion t -> t+1 every layer of ``state`` is drawn with, and its source."""
    pred = state.prediction
    for motion, source in (
        (state.pair.ego_motion, "ground truth / poses"),
        (state.labels.ego_motion, "estimated (coarse ICP)"),
        (None if pred is None else pred.ego_motion, "estimated (the model's)"),
    ):
        if motion is not None:
            return np.asarray(motion, np.float64), source
    return np.eye(4), "none (identity)"


def pc1_in_t(state: FrameState, motion: np.ndarray | None = None) -> np.ndarray:
    """Frame t+1's points in frame t's coordinates (static structure overlaps t's)."""
    if motion is None:
        motion, _ = display_motion(state)
    return transform_points(inv_se3(motion), state.pair.frame1.points).astype(np.float32)


def motion_vectors(points: np.ndarray, flow: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """``inv(motion) · (p + flow) − p``: where each point goes, in t's coordinates."""
    p = np.asarray(points, np.float64)
    return (transform_points(inv_se3(motion), p + flow) - p).astype(np.float32)
