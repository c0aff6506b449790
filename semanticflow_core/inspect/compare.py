"""Two models on the same frame: model B's state beside A's, and the per-point delta the
viewers colour (B's EPE minus A's; without ground truth, how far B's flow is from A's)."""

from __future__ import annotations

import numpy as np

from ..model.infer import Prediction
from ..trace import Trace
from .state import FrameState, ModelSetup, frame_state

#: What :func:`ab_delta` measured: B's EPE minus A's, or ‖F_B − F_A‖.
EPE_DELTA, FLOW_DIFF = "epe_delta_m", "flow_diff_m"


def compare_state(
    a: FrameState, model: ModelSetup | None = None, prediction: Prediction | None = None
) -> FrameState:
    """Model B's state on ``a``'s pair and pseudo-labels: B run from ``model``, or read
    from a file (``prediction``); its own Trace (its GRU iterations)."""
    return frame_state(a.index, a.pair, a.labels, a.labels1, model, Trace(), prediction=prediction)


def ab_delta(a: FrameState, b: FrameState) -> tuple[np.ndarray, str]:
    """(N,) float32 per point of t, and which delta it is: with ground truth B's EPE
    minus A's (negative where B is better; NaN where the ground truth is invalid),
    otherwise ‖F_B − F_A‖ (no sign: nothing says which is right)."""
    if a.epe is not None and b.epe is not None:
        return (b.epe - a.epe).astype(np.float32), EPE_DELTA
    assert a.prediction is not None and b.prediction is not None  # an A/B pair of models
    diff = np.linalg.norm(b.prediction.flow - a.prediction.flow, axis=1)
    return diff.astype(np.float32), FLOW_DIFF
