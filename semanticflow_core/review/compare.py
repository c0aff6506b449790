"""A/B review: where model B's predictions are worse (or better) than model A's.

Per frame t, every ground-truth instance (moving or not: a parked car that B starts to
move counts) with at least ``min_gt_points`` scored points is one unit, and so is every
connected segment (``link_m``) of background points whose EPE changed by more than
``compare_delta_m``. A unit is *worse* when B's mean EPE over it exceeds A's by more than
``compare_delta_m`` (*better*, with ``improved``, when it is lower by as much). Without
ground truth there is no better or worse: the units are the connected segments where
the two flows differ by more than ``compare_delta_m`` (kind *differs*).

Scoring as the review's (:mod:`.report`): badness = min(1, |Δ| / ``epe_severe_m``), the
affected points are the unit's points whose own EPE moved the same way by more than
``compare_delta_m`` (or whose flows differ by that much), severity = badness ·
log2(1 + affected).
"""

from __future__ import annotations

import numpy as np

from .frame import ReviewFrame, connected_segments, describe_instance, groups, make_entry, where
from .report import ReviewConfig, ReviewEntry

SOURCE = "B-vs-A"


def compare_frame(
    x: ReviewFrame,
    flow_a: np.ndarray,
    flow_b: np.ndarray,
    gt_flow: np.ndarray | None,
    cfg: ReviewConfig,
    improved: bool = False,
) -> list[ReviewEntry]:
    """The A/B entries of one frame (module docstring); ``x`` gives the points, the
    scored mask and the ground-truth instances (``x.has_gt``)."""
    if not x.has_gt or gt_flow is None:
        return _differs(x, flow_a, flow_b, cfg)
    assert x.gt_instance is not None  # (x.has_gt)
    ea = np.linalg.norm(flow_a - gt_flow, axis=1)
    eb = np.linalg.norm(flow_b - gt_flow, axis=1)
    sign = -1.0 if improved else 1.0
    moved = sign * (eb - ea) > cfg.compare_delta_m  # each point's EPE moved the asked way
    units = [
        (inst, idx)
        for inst, idx in groups(x.gt_instance, x.scored)
        if len(idx) >= cfg.min_gt_points
    ]
    background = x.scored & (x.gt_instance == 0) & (np.abs(eb - ea) > cfg.compare_delta_m)
    units += [
        (0, idx)
        for _, idx in groups(connected_segments(x.points, background, cfg.link_m), background)
    ]
    out = []
    kind = "better" if improved else "worse"
    for inst, idx in units:
        a, b = float(ea[idx].mean()), float(eb[idx].mean())
        delta = b - a
        affected = idx[moved[idx]]
        if sign * delta <= cfg.compare_delta_m or len(affected) < cfg.min_points:
            continue
        what = describe_instance(x, inst, idx) if inst > 0 else "static background"
        reason = (
            f"{what} ({len(idx)} points, {where(x, idx)}): mean EPE {b:.2f} m with B against "
            f"{a:.2f} m with A ({delta:+.2f} m); {kind} on {len(affected)} of its points"
        )
        badness = min(1.0, abs(delta) / cfg.epe_severe_m)
        details = dict(epe_a_m=a, epe_b_m=b, delta_m=delta, gt_instance=int(inst))
        out.append(make_entry(x, kind, SOURCE, inst, idx, affected, badness, reason, details))
    return out


def _differs(
    x: ReviewFrame, flow_a: np.ndarray, flow_b: np.ndarray, cfg: ReviewConfig
) -> list[ReviewEntry]:
    diff = np.linalg.norm(flow_b - flow_a, axis=1)
    mask = x.scored & (diff > cfg.compare_delta_m)
    out = []
    for _, idx in groups(connected_segments(x.points, mask, cfg.link_m), mask):
        if len(idx) < cfg.min_points:
            continue
        d = float(diff[idx].mean())
        reason = (
            f"a {len(idx)}-point segment ({where(x, idx)}): B's flow differs from A's by "
            f"{d:.2f} m on average (max {diff[idx].max():.2f} m); no ground truth to say "
            "which is right"
        )
        details = dict(mean_diff_m=d, max_diff_m=float(diff[idx].max()))
        badness = min(1.0, d / cfg.epe_severe_m)
        out.append(make_entry(x, "differs", SOURCE, 0, idx, idx, badness, reason, details))
    return out
