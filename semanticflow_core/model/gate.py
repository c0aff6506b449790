"""A do-no-harm gate on the network's flow (``infer --gate``), beyond the paper.

The flow head predicts a residual ΔF for every point it sees, and on real sweeps it
gives static structure that no simulated scene showed it (vegetation, curbs, signs)
tens of centimetres of it. The mask head says, per point, how likely it is foreground
(L_BF's p_fg = 1 − σ(M₀)). The gate keeps ΔF only where the network itself believes the
point moves, and gives every other point the ego flow:

* ``foreground``: where p_fg ≥ ``fg_prob``;
* ``instance``: on the points of the predicted moving instances (:mod:`.instances`:
  the foreground grouped by distance and flow, at least a few points), so a lone
  foreground point in a hedge does not move;
* ``verified``: where p_fg ≥ ``fg_prob``, and on a predicted instance only when its
  motion explains frame t+1 better than standing still: the ``verify_percentile`` of the
  distances from its points moved by F to t+1's nearest points must be below
  ``verify_ratio`` times that when moved by F_ego. A parked car the mask head calls moving (the
  largest harm left on real KITTI sweeps) sits on its own t+1 points under F_ego, and
  goes back to the ego flow. So do the foreground points the instance decoding cut off
  a mover because t+1 shows them standing still (:mod:`.split`: a parked car beside it).

The raw network is what the paper's targets are about; ``bench_real.py`` reports raw
and gated side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..config import Config, param


@dataclass(frozen=True)
class GateConfig(Config):
    """Where the network's residual flow is kept."""

    mode: str = param(
        "off",
        "off: the raw flow; foreground: ΔF where p_fg ≥ fg_prob; instance: ΔF on the "
        "predicted moving instances only; verified: foreground, and each instance only "
        "when its motion explains t+1 better than standing still",
        choices=("off", "foreground", "instance", "verified"),
    )
    fg_prob: float = param(
        0.5, "foreground: the least p_fg that keeps a point's ΔF", lo=0.0, hi=1.0, step=0.05
    )
    verify_ratio: float = param(
        0.9,
        "verified: an instance keeps its ΔF when its median distance to t+1 under F is "
        "below this times that under F_ego",
        lo=0.0,
        hi=2.0,
        step=0.05,
        lo_open=True,
    )
    verify_percentile: float = param(
        90.0,
        "verified: the percentile of the distances compared; a high one, since the sides "
        "of a car moving along its length still touch its old place under F_ego, and only "
        "its ends tell",
        lo=50.0,
        hi=100.0,
        step=5.0,
    )


def gate_keep(
    fg_prob: np.ndarray,
    instance: np.ndarray,
    cfg: GateConfig,
    verify: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """(N,) bool: the points whose residual flow the gate keeps. ``verify`` is (pc0 (N, 3),
    flow (N, 3), ego_flow (N, 3), pc1 (M, 3)) for the ``verified`` mode."""
    if cfg.mode == "off":
        return np.ones(len(fg_prob), bool)
    if cfg.mode == "instance":
        return instance > 0
    keep = fg_prob >= cfg.fg_prob
    if cfg.mode == "verified":
        if verify is None:
            raise ValueError("the verified gate needs (pc0, flow, ego_flow, pc1)")
        for k in static_instances(*verify, instance, cfg.verify_ratio, cfg.verify_percentile):
            keep[instance == k] = False
    return keep


def static_instances(
    pc0: np.ndarray,
    flow: np.ndarray,
    ego_flow: np.ndarray,
    pc1: np.ndarray,
    instance: np.ndarray,
    ratio: float,
    percentile: float = 90.0,
) -> list[int]:
    """Ids of the instances whose motion explains t+1 no better than standing still:
    the ``percentile`` of the NN distances under ``flow`` ≥ ``ratio`` × that under
    ``ego_flow``."""
    ids = np.unique(instance[instance > 0])
    if not len(ids) or not len(pc1):
        return []
    tree = cKDTree(pc1)
    out = []
    for k in ids:
        m = instance == k
        moved = np.percentile(tree.query(pc0[m] + flow[m])[0], percentile)
        still = np.percentile(tree.query(pc0[m] + ego_flow[m])[0], percentile)
        if moved >= ratio * still:
            out.append(int(k))
    return out


def gated(flow: np.ndarray, ego_flow: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``flow`` where ``keep``, ``ego_flow`` elsewhere (float32, (N, 3))."""
    return np.where(keep[:, None], flow, ego_flow).astype(np.float32)
