"""The review's failure detectors: one frame in, its :class:`~.review.ReviewEntry` list out.

Pure functions over a :class:`~.review_frame.ReviewFrame`. Every kind, its badness and
its affected points are defined in :mod:`.review`'s docstring.
"""

from __future__ import annotations

import numpy as np

from ..data.frame import DYNAMIC_SPEED_MPS
from .frame import (
    ReviewFrame,
    connected_segments,
    describe_instance,
    dominant,
    groups,
    make_entry,
    members,
    merged_parts,
    overlap,
    pct,
    split_pieces,
    where,
)
from .report import ReviewConfig, ReviewEntry

_NO_GT = "no ground truth: "
_SLOW = f"predicted residual flow under {DYNAMIC_SPEED_MPS:g} m/s"
_PVL = "pred-vs-labels"
_FLAG = {"labels": "in ψ", "pred": f"predicted dynamic ({_SLOW})"}
_SEG = {"labels": "cluster", "pred": "predicted segment"}
_DYN = {"labels": "ψ-dynamic", "pred": "predicted-dynamic"}


def review_frame(x: ReviewFrame, cfg: ReviewConfig) -> list[ReviewEntry]:
    """Every entry of one frame (unsorted): against ground truth when it has some, else
    the predictions against the pseudo-labels; nothing without either."""
    out: list[ReviewEntry] = []
    if x.has_gt:
        sources = [("labels", x.psi, x.cluster)]
        if x.has_pred:
            assert x.pred_dynamic is not None and x.pred_label is not None
            sources.append(("pred", x.pred_dynamic, x.pred_label))
        for source, flag, ids in sources:
            out += _missed(x, flag, source, cfg)
            out += _false_dynamic(x, flag, ids, source, cfg)
            out += _split_merged(x, ids, source, cfg)
        if x.has_pred:
            out += _flow_outliers(x, cfg)
    elif x.has_pred:
        out += _disagree_dynamic(x, cfg)
        out += _disagree_instance(x, cfg)
        out += _disagree_flow(x, cfg)
    return out


# -- against ground truth ---------------------------------------------------------------


def _missed(x: ReviewFrame, flag, source: str, cfg: ReviewConfig) -> list[ReviewEntry]:
    assert (
        x.gt_objects is not None and x.gt_speed is not None
    )  # called only where the frame has them
    out = []
    for oid, idx in groups(x.gt_objects, x.scored):
        if len(idx) < cfg.min_gt_points:
            continue
        miss = idx[~flag[idx]]
        share = len(miss) / len(idx)
        if share < cfg.missed_share or len(miss) < cfg.min_points:
            continue
        speed = float(x.gt_speed[idx].mean())
        reason = (
            f"moving object {oid} ({len(idx)} points, {speed:.1f} m/s, {where(x, idx)}): "
            f"{pct(share)} of its points ({len(miss)}) are not {_FLAG[source]}"
        )
        d = dict(share_missed=share, speed_mps=speed, object_points=len(idx))
        out.append(make_entry(x, "missed", source, oid, idx, miss, share, reason, d))
    return out


def _false_dynamic(x: ReviewFrame, flag, ids, source: str, cfg) -> list[ReviewEntry]:
    assert (
        x.gt_dynamic is not None and x.gt_instance is not None
    )  # called only where the frame has them
    out = []
    mask = x.scored & flag
    for _, idx in groups(connected_segments(x.points, mask, cfg.link_m), mask):
        static = idx[~x.gt_dynamic[idx]]
        share = len(static) / len(idx)
        if share < cfg.false_dynamic_share or len(static) < cfg.min_points:
            continue
        dom, inst = dominant(ids[static]), dominant(x.gt_instance[static])
        what = f"mostly {_SEG[source]} {dom}" if dom > 0 else f"in no {_SEG[source]}"
        gt = describe_instance(x, inst, static) if inst > 0 else "static background"
        reason = (
            f"{len(static)} {_DYN[source]} points ({pct(share)} of a {len(idx)}-point "
            f"segment, {where(x, idx)}, {what}) are static in the ground truth ({gt})"
        )
        d = dict(share_static=share, gt_instance=inst)
        out.append(make_entry(x, "false_dynamic", source, dom, idx, static, share, reason, d))
    return out


def _split_merged(x: ReviewFrame, ids, source: str, cfg: ReviewConfig) -> list[ReviewEntry]:
    assert x.gt_objects is not None  # called only where the frame has them
    out = []
    ov = overlap(x.gt_objects, ids, x.scored)
    for oid, pieces, best in split_pieces(ov, cfg.split_min_share, cfg.min_gt_points):
        idx = members(x.scored, x.gt_objects, [oid])
        others = members(x.scored & (x.gt_objects == oid), ids, [p for p, _ in pieces[1:]])
        share = len(others) / len(idx)
        if len(others) < cfg.min_points:
            continue
        parts = ", ".join(f"{p} ({pct(k / len(idx))})" for p, k in pieces)
        reason = (
            f"moving object {oid} ({len(idx)} points, {where(x, idx)}) is split over "
            f"{len(pieces)} {_SEG[source]}s: {parts}; {pct(share)} of it lies outside the "
            f"largest (best IoU {best:.2f})"
        )
        d = dict(pieces=len(pieces), largest_share=pieces[0][1] / len(idx), best_iou=best)
        out.append(make_entry(x, "split", source, oid, idx, others, share, reason, d))
    for cid, objs in merged_parts(ov, cfg.merge_min_share, cfg.min_gt_points):
        idx = members(x.scored, ids, [cid])
        others = members(x.scored & (ids == cid), x.gt_objects, [o for o, _, _ in objs[1:]])
        share = len(others) / len(idx)
        if len(others) < cfg.min_points:
            continue
        parts = ", ".join(f"{o} ({k} points, {pct(s)} of it)" for o, k, s in objs)
        reason = (
            f"{_SEG[source]} {cid} ({len(idx)} points, {where(x, idx)}) covers "
            f"{len(objs)} moving objects: {parts}; {pct(share)} of it belongs to other "
            f"objects than the largest"
        )
        d = dict(objects=len(objs), largest_share=objs[0][1] / len(idx))
        out.append(make_entry(x, "merged", source, cid, idx, others, share, reason, d))
    return out


def _flow_outliers(x: ReviewFrame, cfg: ReviewConfig) -> list[ReviewEntry]:
    assert x.gt_objects is not None and x.gt_speed is not None and x.gt_instance is not None
    assert x.epe is not None  # called only where the frame has them
    out, thr = [], cfg.epe_threshold_m
    counted = np.zeros(len(x.points), bool)
    for oid, idx in groups(x.gt_objects, x.scored):
        if len(idx) < cfg.min_gt_points:
            continue
        counted[idx] = True
        e = x.epe[idx]
        over = idx[e > thr]
        if e.mean() <= thr or len(over) < cfg.min_points:
            continue
        b = min(1.0, float(e.mean()) / cfg.epe_severe_m)
        speed = float(x.gt_speed[idx].mean())
        reason = (
            f"moving object {oid} ({len(idx)} points, {speed:.1f} m/s, {where(x, idx)}): "
            f"predicted flow is off by {e.mean():.2f} m on average (max {e.max():.2f} m, "
            f"threshold {thr:.2f} m); {len(over)} points are above the threshold"
        )
        d = dict(mean_epe_m=float(e.mean()), max_epe_m=float(e.max()), speed_mps=speed)
        out.append(make_entry(x, "flow_outlier", "pred", oid, idx, over, b, reason, d))
    # Other points (background, static or small objects): connected groups above threshold.
    mask = x.scored & ~counted & (x.epe > thr)
    for _, idx in groups(connected_segments(x.points, mask, cfg.link_m), mask):
        if len(idx) < cfg.min_points:
            continue
        e = x.epe[idx]
        b = min(1.0, float(e.mean()) / cfg.epe_severe_m)
        inst = dominant(x.gt_instance[idx])
        what = describe_instance(x, inst, idx) if inst > 0 else "static background"
        reason = (
            f"a {len(idx)}-point group of {what} ({where(x, idx)}) has predicted flow "
            f"EPE above {thr:.2f} m: mean {e.mean():.2f} m, max {e.max():.2f} m"
        )
        d = dict(mean_epe_m=float(e.mean()), max_epe_m=float(e.max()))
        out.append(make_entry(x, "flow_outlier", "pred", inst, idx, idx, b, reason, d))
    return out


# -- without ground truth: the predictions against the pseudo-labels --------------------


def _disagree_dynamic(x: ReviewFrame, cfg: ReviewConfig) -> list[ReviewEntry]:
    assert x.pred_label is not None  # called only where the frame has them
    out = []
    for cid, idx in groups(x.cluster, x.scored):
        off = idx[x.pred_label[idx] == 0]
        share = len(off) / len(idx)
        if share >= cfg.disagree_share and len(off) >= cfg.min_points:
            reason = (
                f"{_NO_GT}ψ cluster {cid} ({len(idx)} points, {where(x, idx)}) is dynamic "
                f"in the pseudo-labels, but the model labels {pct(share)} of it "
                f"({len(off)} points) static background (class 0)"
            )
            d = dict(share=share, side="cluster")
            out.append(make_entry(x, "disagree_dynamic", _PVL, cid, idx, off, share, reason, d))
    for lid, idx in groups(x.pred_label, x.scored):
        off = idx[~x.psi[idx]]
        share = len(off) / len(idx)
        if share >= cfg.disagree_share and len(off) >= cfg.min_points:
            reason = (
                f"{_NO_GT}predicted segment {lid} ({len(idx)} points, {where(x, idx)}) is "
                f"a dynamic instance for the model, but {pct(share)} of it ({len(off)} "
                f"points) is static in ψ"
            )
            d = dict(share=share, side="prediction")
            out.append(make_entry(x, "disagree_dynamic", _PVL, lid, idx, off, share, reason, d))
    return out


def _disagree_instance(x: ReviewFrame, cfg: ReviewConfig) -> list[ReviewEntry]:
    assert x.pred_label is not None  # called only where the frame has them
    out = []
    ov = overlap(x.cluster, x.pred_label, x.scored)
    for cid, pieces, best in split_pieces(ov, cfg.split_min_share, cfg.min_gt_points):
        idx = members(x.scored, x.cluster, [cid])
        others = members(x.scored & (x.cluster == cid), x.pred_label, [p for p, _ in pieces[1:]])
        share = len(others) / len(idx)
        if len(others) >= cfg.min_points:
            parts = ", ".join(f"{p} ({pct(k / len(idx))})" for p, k in pieces)
            reason = (
                f"{_NO_GT}ψ cluster {cid} ({len(idx)} points, {where(x, idx)}) is split "
                f"over {len(pieces)} predicted segments: {parts} (best IoU {best:.2f})"
            )
            d = dict(side="cluster split", pieces=len(pieces), best_iou=best)
            e = make_entry(x, "disagree_instance", _PVL, cid, idx, others, share, reason, d)
            out.append(e)
    for lid, parts in merged_parts(ov, cfg.merge_min_share, cfg.min_gt_points):
        idx = members(x.scored, x.pred_label, [lid])
        others = members(x.scored & (x.pred_label == lid), x.cluster, [c for c, _, _ in parts[1:]])
        share = len(others) / len(idx)
        if len(others) >= cfg.min_points:
            text = ", ".join(f"{c} ({k} points, {pct(s)} of it)" for c, k, s in parts)
            reason = (
                f"{_NO_GT}predicted segment {lid} ({len(idx)} points, {where(x, idx)}) "
                f"covers {len(parts)} ψ clusters: {text}"
            )
            d = dict(side="segment merges", clusters=len(parts))
            e = make_entry(x, "disagree_instance", _PVL, lid, idx, others, share, reason, d)
            out.append(e)
    return out


def _disagree_flow(x: ReviewFrame, cfg: ReviewConfig) -> list[ReviewEntry]:
    assert x.pred_dynamic is not None and x.pred_speed is not None
    assert x.pred_label is not None  # called only where the frame has them
    out = []
    mask = x.scored & x.psi
    for _, idx in groups(connected_segments(x.points, mask, cfg.link_m), mask):
        off = idx[~x.pred_dynamic[idx]]
        share = len(off) / len(idx)
        if share >= cfg.disagree_share and len(off) >= cfg.min_points:
            v, cid = float(x.pred_speed[idx].mean()), dominant(x.cluster[idx])
            reason = (
                f"{_NO_GT}the model's flow does not move a {len(idx)}-point ψ-dynamic "
                f"segment ({where(x, idx)}, mostly cluster {cid}): {pct(share)} of it "
                f"({len(off)} points) has {_SLOW} (mean {v:.2f} m/s)"
            )
            d = dict(share=share, pred_speed_mps=v, side="ψ moves")
            out.append(make_entry(x, "disagree_flow", _PVL, cid, idx, off, share, reason, d))
    mask = x.scored & x.pred_dynamic
    for _, idx in groups(connected_segments(x.points, mask, cfg.link_m), mask):
        off = idx[~x.psi[idx]]
        share = len(off) / len(idx)
        if share >= cfg.disagree_share and len(off) >= cfg.min_points:
            v, lid = float(x.pred_speed[idx].mean()), dominant(x.pred_label[idx])
            reason = (
                f"{_NO_GT}the model's flow moves a {len(idx)}-point segment "
                f"({where(x, idx)}, mean residual {v:.2f} m/s, mostly predicted label "
                f"{lid}) that ψ calls static ({pct(share)}, {len(off)} points)"
            )
            d = dict(share=share, pred_speed_mps=v, side="model moves")
            out.append(make_entry(x, "disagree_flow", _PVL, lid, idx, off, share, reason, d))
    return out
