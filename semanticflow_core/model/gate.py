"""A do-no-harm gate on the network's flow (``infer --gate``), beyond the paper.

The flow head predicts a residual ΔF for every point it sees, and on real sweeps it
gives static structure that no simulated scene showed it (vegetation, curbs, signs)
tens of centimetres of it. The mask head says, per point, how likely it is foreground
(L_BF's p_fg = 1 − σ(M₀)). The gate keeps ΔF only where the network itself believes the
point moves, and gives every other point the ego flow:

* ``foreground``: where p_fg ≥ ``fg_prob``;
* ``instance``: on the points of the predicted moving instances (:mod:`.instances`:
  the foreground grouped by distance and flow, at least a few points), so a lone
  foreground point in a hedge does not move.

The raw network is what the paper's targets are about; ``bench_real.py`` reports raw
and gated side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config, param


@dataclass(frozen=True)
class GateConfig(Config):
    """Where the network's residual flow is kept."""

    mode: str = param(
        "off",
        "off: the raw flow; foreground: ΔF where p_fg ≥ fg_prob; instance: ΔF on the "
        "predicted moving instances only",
        choices=("off", "foreground", "instance"),
    )
    fg_prob: float = param(
        0.5, "foreground: the least p_fg that keeps a point's ΔF", lo=0.0, hi=1.0, step=0.05
    )


def gate_keep(fg_prob: np.ndarray, instance: np.ndarray, cfg: GateConfig) -> np.ndarray:
    """(N,) bool: the points whose residual flow the gate keeps."""
    if cfg.mode == "off":
        return np.ones(len(fg_prob), bool)
    if cfg.mode == "foreground":
        return fg_prob >= cfg.fg_prob
    return instance > 0


def gated(flow: np.ndarray, ego_flow: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``flow`` where ``keep``, ``ego_flow`` elsewhere (float32, (N, 3))."""
    return np.where(keep[:, None], flow, ego_flow).astype(np.float32)
