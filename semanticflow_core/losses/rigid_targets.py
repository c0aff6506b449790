"""Cluster-flow targets for training: SeFlow's, or each cluster fitted rigidly to t+1.

SeFlow's cluster loss (eqs. 8–11, :func:`~..losses.seflow.cluster_targets`) pulls every
point of a dynamic cluster to one translation, read off one point's nearest neighbour.
That is the uniform-motion assumption the paper's section 3.3 faults for turning
objects, and the one neighbour is often the wrong one: on 56 training pairs (8 scenes of
family 11000) the targets are 0.38 m from the true flow on the moving points (median
0.18 m), and a fifth of those points sit in clusters whose target points sideways or
backwards (docs/model.md).

``cluster_target = "rigid"`` (beyond the paper) replaces each cluster's target by a rigid
motion measured against frame t+1: point-to-point ICP (open3d) from the cluster's
ego-compensated points to t+1's points around them, started from several translations
(SeFlow's, the shift of the centroid onto t+1's dynamic points nearby, and none), the
best fit kept when it reaches ``min_fitness`` (:func:`..rigid.best_fit`: the highest
fitness, near-ties by the lower RMSE). A cluster with no accepted fit keeps SeFlow's
target. The targets depend only on the fixed points, so the
pair cache computes them once per pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..config import Config, param
from ..rigid import best_fit, box_around, centroid_start
from .seflow import cluster_targets


@dataclass(frozen=True)
class RigidTargetConfig(Config):
    """How each cluster's rigid motion to t+1 is searched for and when it is accepted."""

    search_m: float = param(
        2.5, "t+1's points this far around the cluster are its candidates (m)", lo=0.1, hi=20.0
    )
    max_corr_m: float = param(0.3, "ICP correspondence distance (m)", lo=0.01, hi=5.0)
    iterations: int = param(30, "ICP iterations per start", lo=1, hi=1000)
    min_fitness: float = param(0.5, "least ICP fitness to accept a fit", lo=0.0, hi=1.0)
    min_points: int = param(10, "least points of a cluster (and of t+1 near it)", lo=3, hi=10**6)
    polish: bool = param(
        False,
        "polish the best fit point-to-plane (rigid.best_fit): point-to-point ICP leaves a "
        "close car's target about 0.2 m short of its motion (the AV2 pair's car at 5 m: "
        "0.64 of 0.82 m, and the model learnt 0.64; docs/experiments/2026-12-24-what-moves.md)",
    )


def rigid_cluster_targets(
    pc0: np.ndarray,
    ego_flow: np.ndarray,
    pc1: np.ndarray,
    cluster0: np.ndarray,
    dyn1: np.ndarray,
    cfg: RigidTargetConfig = RigidTargetConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Per-point target flow (N, 3) float32 and which points have one (N,) bool."""
    t = torch.from_numpy
    seflow, has_t = cluster_targets(t(pc0), t(ego_flow), t(pc1), t(cluster0), t(dyn1))
    target, has = seflow.numpy().astype(np.float64), has_t.numpy()
    comp = (pc0 + ego_flow).astype(np.float64)  # the points of t in t+1's coordinates
    dst_all = pc1.astype(np.float64)
    for c in np.unique(cluster0[cluster0 > 0]):
        sel = np.flatnonzero(cluster0 == c)
        if len(sel) < cfg.min_points:
            continue
        src = comp[sel]
        near = box_around(src, dst_all, cfg.search_m)
        if near.sum() < cfg.min_points:
            continue
        dst = dst_all[near]
        starts = [np.zeros(3)]
        if has[sel[0]]:
            starts.append(target[sel[0]] - ego_flow[sel[0]])
        shift = centroid_start(src, dst, dyn1[near], cfg.min_points)
        if shift is not None:
            starts.append(shift)
        best = best_fit(
            src, dst, starts, cfg.max_corr_m, cfg.iterations, cfg.min_fitness, cfg.polish
        )
        if best is not None:
            target[sel] = best.apply(src) - pc0[sel]
            has[sel] = True
    return target.astype(np.float32), has
