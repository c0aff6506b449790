"""Scores of instances over time: LSTQ's association and classification terms for moving
objects (Aygün et al., 4D Panoptic LiDAR Segmentation, CVPR 2021), and id switches.

Pooled over every frame of a sequence, for ground-truth tracks g (the moving objects'
persistent instance ids) and predicted tracks p (their track ids), on the scored points:

* TPA(p, g) = |p ∩ g|, FNA = |g| − TPA, FPA = |p| − TPA (points, all frames together);
* S_assoc = 1/|G| Σ_g 1/|g| Σ_{p ∩ g ≠ ∅} TPA(p, g) · TPA / (TPA + FNA + FPA): each
  object's points weighted by how well the track that holds them is that object alone;
* S_cls = the IoU of "on a moving track" against "on a moving object" (one class);
* LSTQ = √(S_cls · S_assoc);
* an object with fewer than ``min_points`` (50) points in a frame is ignored in that
  frame, its points left out of both sides (the 4D panoptic evaluation's rule, and PQ's
  here);
* id switches: for each object, in each frame it has at least ``min_points`` scored
  points, the track holding most of them; a switch is a change of that track from the
  object's previous such frame. Reported per 100 object-frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrackingScores:
    s_assoc: float
    s_cls: float
    lstq: float
    id_switches: int
    object_frames: int
    objects: int
    tracks: int

    @property
    def switches_per_100(self) -> float:
        return 100.0 * self.id_switches / self.object_frames if self.object_frames else np.nan

    def to_json(self) -> dict:
        return {"s_assoc": self.s_assoc, "s_cls": self.s_cls, "lstq": self.lstq,
                "id_switches": self.id_switches, "object_frames": self.object_frames,
                "id_switches_per_100": self.switches_per_100, "objects": self.objects,
                "tracks": self.tracks}  # fmt: skip


def tracking_scores(
    gt: list[np.ndarray], pred: list[np.ndarray], min_points: int = 50
) -> TrackingScores:
    """The module docstring's scores of ``pred`` (per frame, (N,) track ids, 0 = none)
    against ``gt`` (per frame, (N,) moving-object ids, 0 = none), both over the scored
    points of each frame only. As in the 4D panoptic evaluation (and PQ here), an object
    with fewer than ``min_points`` points in a frame is ignored there: its points leave
    both sides."""
    if len(gt) != len(pred):
        raise ValueError("tracking_scores: one prediction per ground-truth frame")
    gt, pred = _without_small(gt, pred, min_points)
    g = np.concatenate(gt).astype(np.int64) if gt else np.zeros(0, np.int64)
    p = np.concatenate(pred).astype(np.int64) if pred else np.zeros(0, np.int64)
    on_g, on_p = g > 0, p > 0
    union = int((on_g | on_p).sum())
    s_cls = float((on_g & on_p).sum()) / union if union else np.nan
    g_ids, g_size = np.unique(g[on_g], return_counts=True)
    p_ids, p_size = np.unique(p[on_p], return_counts=True)
    p_of = dict(zip(p_ids.tolist(), p_size.tolist(), strict=True))
    both = on_g & on_p
    pairs, tpa = np.unique(np.stack([g[both], p[both]], 1), axis=0, return_counts=True)
    per_g: dict[int, float] = {}
    size_g = dict(zip(g_ids.tolist(), g_size.tolist(), strict=True))
    for (gi, pi), t in zip(pairs.tolist(), tpa.tolist(), strict=True):
        iou = t / (size_g[gi] + p_of[pi] - t)
        per_g[gi] = per_g.get(gi, 0.0) + t * iou
    s_assoc = float(np.mean([per_g.get(k, 0.0) / size_g[k] for k in size_g])) if size_g else np.nan
    switches, object_frames = _switches(gt, pred, min_points)
    lstq = float(np.sqrt(s_cls * s_assoc)) if np.isfinite(s_cls * s_assoc) else np.nan
    return TrackingScores(s_assoc, s_cls, lstq, switches, object_frames, len(size_g), len(p_of))


def _without_small(
    gt: list[np.ndarray], pred: list[np.ndarray], min_points: int
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    out_g, out_p = [], []
    for g, p in zip(gt, pred, strict=True):
        ids, n = np.unique(g[g > 0], return_counts=True)
        keep = ~np.isin(g, ids[n < min_points])
        out_g.append(g[keep])
        out_p.append(p[keep])
    return out_g, out_p


def _switches(gt: list[np.ndarray], pred: list[np.ndarray], min_points: int) -> tuple[int, int]:
    last: dict[int, int] = {}
    switches = object_frames = 0
    for g, p in zip(gt, pred, strict=True):
        for k in np.unique(g[g > 0]).tolist():
            on = g == k
            if on.sum() < min_points:
                continue
            object_frames += 1
            held = p[on & (p > 0)]
            if not len(held):
                continue
            ids, n = np.unique(held, return_counts=True)
            top = int(ids[np.argmax(n)])
            if k in last and last[k] != top:
                switches += 1
            last[k] = top
    return switches, object_frames
