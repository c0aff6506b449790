"""SeFlow's four self-supervised flow losses.

Zhang, Yang, Li, Andersson, Jensfelt: "SeFlow: A Self-Supervised Scene Flow Method in
Autonomous Driving", ECCV 2024 (and its code in OpenSceneFlow). Here the model's flow is
the full flow F = F_ego + ΔF (DESIGN.md's convention: ``pc0 + F`` lies in frame t+1's
coordinates), so SeFlow's residual-flow terms are written with ΔF = F − F_ego.

* chamfer: truncated chamfer distance between ``pc0 + F`` and ``pc1``, both directions;
  SeFlow uses squared distances and drops pairs farther than 2 m (d² > 4).
* dynamic chamfer: the same between the dynamic points (pseudo-label ψ) of both frames.
* static flow: ‖ΔF‖ on points the pseudo-labels call static (SeFlow eq. 6).
* cluster flow (SeFlow eqs. 8–11): within each dynamic cluster, the point farthest from
  frame t+1 after ego compensation whose nearest neighbour in t+1 is dynamic defines the
  cluster's flow, ``pc1[nn] − pc0``; every point of the cluster is pulled to it.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .common import LossTerm, make_term, nearest


def chamfer_loss(warped0: Tensor, pc1: Tensor, truncate_m: float = 2.0) -> LossTerm:
    """Truncated two-sided chamfer (squared distances, pairs beyond ``truncate_m`` dropped)."""
    d0, _ = nearest(warped0, pc1)
    d1, _ = nearest(pc1, warped0)
    t2 = truncate_m**2
    return make_term(d0, d0 <= t2, d1, d1 <= t2)


def dynamic_chamfer_loss(
    warped0: Tensor,
    pc1: Tensor,
    dyn0: Tensor,
    dyn1: Tensor,
    truncate_m: float = 2.0,
    min_points: int = 8,
) -> LossTerm:
    """Chamfer between the dynamic points of t (warped) and of t+1; 0 with too few."""
    per0 = warped0.new_zeros(len(warped0))
    per1 = pc1.new_zeros(len(pc1))
    if int(dyn0.sum()) < min_points or int(dyn1.sum()) < min_points:
        return make_term(per0, dyn0 & False, per1, dyn1 & False)
    t2 = truncate_m**2
    d0, _ = nearest(warped0[dyn0], pc1[dyn1])
    d1, _ = nearest(pc1[dyn1], warped0[dyn0])
    per0 = per0.index_put((dyn0.nonzero(as_tuple=True)[0],), d0)
    per1 = per1.index_put((dyn1.nonzero(as_tuple=True)[0],), d1)
    c0 = torch.zeros_like(dyn0)
    c0[dyn0] = d0 <= t2
    c1 = torch.zeros_like(dyn1)
    c1[dyn1] = d1 <= t2
    return make_term(per0, c0, per1, c1)


def static_flow_loss(residual: Tensor, static0: Tensor) -> LossTerm:
    """‖ΔF‖ averaged over the points labelled static."""
    return make_term(torch.linalg.vector_norm(residual, dim=1), static0)


def cluster_targets(
    pc0: Tensor, ego_flow: Tensor, pc1: Tensor, cluster0: Tensor, dyn1: Tensor
) -> tuple[Tensor, Tensor]:
    """Per-point target flow of SeFlow's cluster loss, and which points have one.

    For each cluster id > 0: rank its points by the distance of ``pc0 + ego_flow`` to
    its nearest point of t+1 (largest first) and take the first whose nearest point is
    dynamic at t+1; the cluster's target is that neighbour minus the point.
    """
    with torch.no_grad():
        d2, nn = nearest(pc0 + ego_flow, pc1)
        target = torch.zeros_like(pc0)
        has = torch.zeros(len(pc0), dtype=torch.bool, device=pc0.device)
        for c in torch.unique(cluster0[cluster0 > 0]):
            members = (cluster0 == c).nonzero(as_tuple=True)[0]
            ranked = members[torch.argsort(d2[members], descending=True)]
            good = ranked[dyn1[nn[ranked]]]
            if len(good) == 0:
                continue
            p = good[0]
            target[members] = pc1[nn[p]] - pc0[p]
            has[members] = True
    return target, has


def cluster_flow_loss(
    flow: Tensor,
    target: Tensor,
    has_target: Tensor,
    cluster0: Tensor | None = None,
    weight: Tensor | None = None,
) -> LossTerm:
    """‖F − cluster target‖ averaged over the clustered points that have a target.

    With ``cluster0`` (balanced, beyond SeFlow) every cluster weighs the same instead of
    every point: each point's value is scaled by (points counted) / (clusters × points
    of its cluster), so the mean over the counted points is the mean over clusters of
    each cluster's mean. A walker's 60 points then pull as hard as a close car's 1,000.
    ``weight`` (N,) multiplies each point's value on top (``LossConfig.slow_cluster_weight``)."""
    per = torch.linalg.vector_norm(flow - target, dim=1)
    if weight is not None:
        per = per * weight
    if cluster0 is not None and bool(has_target.any()):
        ids, inverse, counts = torch.unique(
            cluster0[has_target], return_inverse=True, return_counts=True
        )
        scale = per.new_zeros(len(per))
        w = has_target.sum().to(per.dtype) / (len(ids) * counts.to(per.dtype))
        scale[has_target] = w[inverse]
        per = per * scale
    return make_term(per, has_target)
