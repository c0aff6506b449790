"""Rigid refinement of the network's flow (``infer --refine rigid``), beyond the paper.

Each predicted instance that moves (its mean flow beyond the ego flow is at least
``min_motion_m``) is treated as one rigid body and fitted onto frame t+1 by ICP from
several starts (:mod:`..rigid`): the rigid motion closest to the network's flow (Kabsch),
the ego motion alone, no motion in the ego frame (a car followed at the ego's speed),
and the shifts of its ego-moved centroid onto the centroids of the t+1 objects nearby
that hold moving points (points of t+1 that no ego-moved point of t
explains; the seed ICP-Flow and the rigid cluster targets use), polished point-to-plane
(``polish`` of :func:`..rigid.best_fit`). The best fit replaces the
instance's flow when it holds (fitness at least ``min_fitness``): the network's error is
what this is for (a car given 0.3 m of its 1.1 m), so there is no fixed cap on the
change, only a plausibility rule relative to the network's own motion
(``max_change_ratio``: scaling it is allowed, jumping onto a neighbour is not). What the
network calls static (instance 0, or an instance moving less than ``min_motion_m``)
keeps the network's flow. The raw network is what the paper's targets are about; this
is an option on top.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..config import Config, param
from ..rigid import (
    RigidSearchConfig,
    box_around,
    centroid_transforms,
    fit_object,
    kabsch,
    moving_points1,
)


@dataclass(frozen=True)
class RefineConfig(Config):
    """When an instance counts as moving, where its fit is searched, when it is accepted."""

    min_motion_m: float = param(
        0.05, "least mean |F − F_ego| of an instance to refine it (m per frame)", lo=0.0, hi=10.0
    )
    min_points: int = param(10, "least points of an instance to refine it", lo=3, hi=10**6)
    max_change_ratio: float = param(
        1.5,
        "a fit whose mean motion beyond the ego's differs from the network's by more than "
        "this many times the network's (plus max_corr_m) is refused: it may scale the "
        "network's motion (0.64 -> 0.82 m, 0.75 -> 1.5 m), not jump to a neighbour 3 m "
        "away against the network's 0.7 m (a validation cyclist)",
        lo=0.0,
        hi=100.0,
    )
    search: RigidSearchConfig = dataclasses.field(
        default_factory=RigidSearchConfig,
        metadata={"doc": "the fit's search, starts and acceptance (rigid.py)"},
    )


@dataclass(frozen=True)
class Refinement:
    flow: np.ndarray  # (N, 3) float32
    refined: np.ndarray  # (K,) instance ids whose flow was replaced by the fit


def refine_rigid(
    pc0: np.ndarray,
    pc1: np.ndarray,
    flow: np.ndarray,
    label: np.ndarray,
    ego_flow: np.ndarray,
    seen1: np.ndarray | None = None,
    cfg: RefineConfig = RefineConfig(),
) -> Refinement:
    """``flow`` with every moving instance of ``label`` (> 0) replaced by its best rigid
    fit to ``pc1`` (only the points ``seen1``, e.g. non-ground, when given)."""
    out = flow.astype(np.float64)
    target = (pc1[seen1] if seen1 is not None else pc1).astype(np.float64)
    comp_all = pc0.astype(np.float64) + ego_flow
    refined = []
    moving1 = None  # computed once, for the first instance that needs it
    for k in np.unique(label[label > 0]):
        sel = np.flatnonzero(label == k)
        if len(sel) < cfg.min_points:
            continue
        if np.linalg.norm(flow[sel] - ego_flow[sel], axis=1).mean() < cfg.min_motion_m:
            continue
        src = pc0[sel].astype(np.float64)
        moved, comp = src + out[sel], comp_all[sel]
        sc = cfg.search
        near = box_around(np.concatenate([moved, comp]), target, sc.search_m)
        if near.sum() < cfg.min_points:
            continue
        if moving1 is None:
            moving1 = moving_points1(comp_all, target, sc.moving_gap_m)
        dst = target[near]
        ego_T = kabsch(src, comp)
        centroids = centroid_transforms(ego_T, comp, dst, moving1[near], sc, cfg.min_points)
        # the network first: in a tie (a flank, a wall) its flow is kept
        starts = [kabsch(src, moved), ego_T, np.eye(4), *centroids]
        net = (moved - comp).mean(0)  # the network's mean motion beyond the ego's
        limit = sc.max_corr_m + cfg.max_change_ratio * float(np.linalg.norm(net))

        def plausible(f, src=src, comp=comp, net=net, limit=limit) -> bool:
            return float(np.linalg.norm((f.apply(src) - comp).mean(0) - net)) <= limit

        fit = fit_object(src, dst, starts, sc, plausible)
        if fit is not None:
            out[sel] = fit.apply(src) - src
            refined.append(int(k))
    return Refinement(out.astype(np.float32), np.array(refined, np.int64))
