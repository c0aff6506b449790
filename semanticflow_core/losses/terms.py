"""The total self-supervised loss: every term, scaled by its weight, all returned.

Like nerfstudio's ``get_loss_dict``: :func:`loss_terms` returns each named term (value
and per-point values, unweighted) and :func:`total` their weighted sum, so every term
can be logged and drawn. The presets are the rows of the paper's Table 3 (ablation).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from ..grouping import group_instances
from ..trace import Trace
from .common import LossTerm
from .config import LossConfig
from .neighbourhoods import SmcGraph, smc_graph, smc_neighbourhoods
from .rigid_targets import RigidTargetConfig, rigid_cluster_targets
from .seflow import (
    chamfer_loss,
    cluster_flow_loss,
    cluster_targets,
    dynamic_chamfer_loss,
    static_flow_loss,
)
from .semantic import balanced_focal_loss, dom_loss, rigid_loss, smoothness_loss


@dataclass(frozen=True)
class LossInputs:
    """One frame pair's self-supervision, as tensors on the model's device.

    Attributes:
        pc0: (N, 3) points of t.  pc1: (M, 3) points of t+1.
        ego_flow: (N, 3) flow of the points of t under F_ego.
        dyn0, dyn1: (N,), (M,) bool coarse ψ of each frame.
        cluster0: (N,) int cluster ids of t after consensus (0 = none): the instance
            pseudo-labels l̂, whose foreground y = H(l̂) L_BF and L_DOM use.
        smc: L_SMC's neighbour graph of pc0 (built once per pair by the dataset); None
            builds it here.
        cluster_target, cluster_has: SeFlow's cluster-flow targets (N, 3) and which points
            have one; they depend only on the fixed points, so the dataset makes them
            once per pair. None computes them here.
        walker: (N,) bool the points of clusters measured at walking speed over ±K
            frames (:func:`.slow_targets.walking`), which ``slow_cluster_weight`` weighs
            in the cluster loss; None: no point is one.
    """

    pc0: Tensor
    pc1: Tensor
    ego_flow: Tensor
    dyn0: Tensor
    dyn1: Tensor
    cluster0: Tensor
    smc: SmcGraph | None = None
    cluster_target: Tensor | None = None
    cluster_has: Tensor | None = None
    walker: Tensor | None = None

    @property
    def foreground(self) -> Tensor:
        """(N,) bool y = H(l̂): in a kept pseudo-label cluster."""
        return self.cluster0 > 0


def loss_terms(
    x: LossInputs,
    flow: Tensor,
    logits: Tensor,
    cfg: LossConfig,
    generator: torch.Generator | None = None,
) -> dict[str, LossTerm]:
    """Every active term for one pair, unweighted. ``flow`` is F (N, 3), ``logits`` M (N, C).

    :func:`trace_terms` records the result for the workbench."""
    out: dict[str, LossTerm] = {}
    warped = x.pc0 + flow
    if cfg.chamfer:
        out["chamfer"] = chamfer_loss(warped, x.pc1, cfg.truncate_m)
    if cfg.dynamic_chamfer:
        out["dynamic_chamfer"] = dynamic_chamfer_loss(warped, x.pc1, x.dyn0, x.dyn1, cfg.truncate_m)
    if cfg.static:
        out["static"] = static_flow_loss(flow - x.ego_flow, ~x.dyn0)
    if cfg.cluster:
        target, has = x.cluster_target, x.cluster_has
        if target is None or has is None:
            target, has = cluster_flow_targets(x, cfg)
        weight = None
        if cfg.slow_cluster_weight != 1.0 and x.walker is not None:
            weight = torch.where(x.walker, cfg.slow_cluster_weight, 1.0).to(flow.dtype)
        out["cluster"] = cluster_flow_loss(
            flow, target, has, x.cluster0 if cfg.cluster_balance else None, weight
        )
    if cfg.bf:
        out["bf"] = balanced_focal_loss(
            logits, x.foreground, cfg.focal_alpha, cfg.focal_gamma, cfg.focal_beta
        )
    if cfg.rigid:
        out["rigid"] = _rigid(x, flow, logits, cfg)
    if cfg.smc:
        graph = x.smc or smc_graph_for(x.pc0.detach().cpu().numpy(), cfg)
        out["smc"] = smoothness_loss(logits, graph)
    if cfg.dom:
        out["dom"] = dom_loss(
            x.pc0, logits, x.foreground, cfg.dom_delta_m, cfg.dom_points, generator
        )
    return out


def cluster_flow_targets(x: LossInputs, cfg: LossConfig) -> tuple[Tensor, Tensor]:
    """The cluster loss's per-point targets and which points have one, as
    ``cfg.cluster_target`` asks (what the training dataset caches per pair)."""
    if cfg.cluster_target == "seflow":
        return cluster_targets(x.pc0, x.ego_flow, x.pc1, x.cluster0, x.dyn1)
    pc0, ego, pc1, cluster0, dyn1 = (
        a.detach().cpu().numpy() for a in (x.pc0, x.ego_flow, x.pc1, x.cluster0, x.dyn1)
    )
    polish = cfg.cluster_target == "rigid_plane"
    rigid = RigidTargetConfig(polish=polish)
    target, has = rigid_cluster_targets(pc0, ego, pc1, cluster0, dyn1, rigid)
    return torch.from_numpy(target).to(x.pc0.device), torch.from_numpy(has).to(x.pc0.device)


def _rigid(x: LossInputs, flow: Tensor, logits: Tensor, cfg: LossConfig) -> LossTerm:
    """L_Rigid over the argmax slots, or over the predicted instances (a fixed, binary
    partition per step: no gradient flows through the grouping)."""
    c = logits.shape[1]
    if not cfg.rigid_on_instances:
        return rigid_loss(x.pc0, flow, logits.detach().argmax(dim=1), c)
    fg = (torch.sigmoid(logits.detach()[:, 0]) < 0.5).cpu().numpy()
    inst = group_instances(
        x.pc0.detach().cpu().numpy(),
        flow.detach().cpu().numpy(),
        fg,
        cfg.rigid_link_m,
        cfg.rigid_max_flow_diff_m,
        3,  # the paper's: a mask under 3 points is skipped
    )
    labels = torch.as_tensor(inst, dtype=torch.long, device=flow.device)
    return rigid_loss(x.pc0, flow, labels, c, num_masks=int(inst.max()))


def smc_graph_for(points, cfg: LossConfig) -> SmcGraph:
    """L_SMC's neighbour graph of ``points`` (N, 3) numpy, with ``cfg``'s k, r, cap and
    weights (what the training dataset builds once per pair)."""
    nb = smc_neighbourhoods(points, cfg.smc_k, cfg.smc_radius_m, cfg.smc_ball_k)
    return smc_graph(nb, cfg.smc_w_knn, cfg.smc_w_ball)


def trace_terms(trace: Trace, terms: dict[str, LossTerm], frame: int | None = None) -> None:
    """Record each term's value and per-point values under ``loss`` (plain arrays)."""
    for name, t in terms.items():
        trace.put("loss", name, t.per_point.detach().cpu().numpy(), frame)
        trace.put("loss", f"{name}_counted", t.counted.detach().cpu().numpy(), frame)
        trace.put("loss", f"{name}_value", t.value.detach().item(), frame)


def total(terms: dict[str, LossTerm], cfg: LossConfig) -> Tensor:
    """Σ weight · value over the terms."""
    values = [getattr(cfg, name) * t.value for name, t in terms.items()]
    return torch.stack(values).sum() if values else torch.zeros(())


def with_weights(cfg: LossConfig, **weights: Any) -> LossConfig:
    return dataclasses.replace(cfg, **weights)
