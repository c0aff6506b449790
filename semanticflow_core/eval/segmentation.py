"""Instance-segmentation metrics, vectorised (no N×N matrices).

Definitions follow OGC (``metrics/seg_metric.py``): a predicted segment and a ground-truth
object match when their IoU is at least 0.5 (one-to-one; above 0.5 a match is unique);
precision = TP / #pred, recall = TP / #gt, F1 their harmonic mean, and panoptic quality
PQ = Σ IoU(TP) / (TP + FP/2 + FN/2). Label 0 is "no instance" in both.

Ground-truth objects with fewer than ``min_gt_points`` points are ignored: they are not
counted as misses, and a prediction matching one is not counted as a false positive.

The Rand index counts point pairs on which the two labelings agree (same/same or
different/different), from the contingency table.

Average precision is COCO's 101-point interpolated AP at IoU 0.5 (as OGC's
``calculate_AP``), over predictions with confidence scores pooled across frames; mIoU is
OGC's Hungarian-matched mean IoU per scan. Both build a (segments x objects) IoU matrix
from the sparse contingency, never a point x point one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class InstanceMatch:
    """Matching of one frame's (or a pooled set's) segments.

    Attributes:
        tp_ious: IoUs of the matched pairs.
        num_pred: predicted segments counted (ignored-object matches excluded).
        num_gt: ground-truth objects counted (small ones excluded).
    """

    tp_ious: np.ndarray
    num_pred: int
    num_gt: int

    @property
    def tp(self) -> int:
        return len(self.tp_ious)

    def __add__(self, other: InstanceMatch) -> InstanceMatch:
        return InstanceMatch(
            np.concatenate([self.tp_ious, other.tp_ious]),
            self.num_pred + other.num_pred,
            self.num_gt + other.num_gt,
        )

    @property
    def precision(self) -> float:
        return self.tp / self.num_pred if self.num_pred else float("nan")

    @property
    def recall(self) -> float:
        return self.tp / self.num_gt if self.num_gt else float("nan")

    @property
    def f1(self) -> float:
        denom = self.num_pred + self.num_gt
        return 2 * self.tp / denom if denom else float("nan")

    @property
    def pq(self) -> float:
        fp, fn = self.num_pred - self.tp, self.num_gt - self.tp
        denom = self.tp + 0.5 * fp + 0.5 * fn
        return float(self.tp_ious.sum() / denom) if denom else float("nan")


EMPTY = InstanceMatch(np.zeros(0), 0, 0)


def contingency(pred: np.ndarray, gt: np.ndarray):
    """Sparse contingency of two labelings: unique ids, and counts per (pred, gt) pair."""
    p_ids, p_inv = np.unique(pred, return_inverse=True)
    g_ids, g_inv = np.unique(gt, return_inverse=True)
    pair = p_inv.ravel().astype(np.int64) * len(g_ids) + g_inv.ravel()
    keys, counts = np.unique(pair, return_counts=True)
    return p_ids, g_ids, keys // len(g_ids), keys % len(g_ids), counts


def match_instances(
    pred: np.ndarray, gt: np.ndarray, iou_threshold: float = 0.5, min_gt_points: int = 50
) -> InstanceMatch:
    """One-to-one matching of predicted segments to ground-truth objects at IoU ≥ threshold."""
    pred = np.asarray(pred)
    gt = np.asarray(gt)
    p_ids, g_ids, pi, gi, inter = contingency(pred, gt)
    p_size = np.bincount(pi, weights=inter, minlength=len(p_ids))
    g_size = np.bincount(gi, weights=inter, minlength=len(g_ids))
    real = (p_ids[pi] != 0) & (g_ids[gi] != 0)
    pi, gi, inter = pi[real], gi[real], inter[real]
    iou = inter / (p_size[pi] + g_size[gi] - inter)
    order = np.argsort(-iou, kind="stable")
    used_p, used_g = set(), set()
    tp, ignored_pred = [], set()
    small = g_size < min_gt_points
    for k in order:
        if iou[k] < iou_threshold:
            break
        a, b = int(pi[k]), int(gi[k])
        if a in used_p or b in used_g:
            continue
        used_p.add(a)
        used_g.add(b)
        if small[b]:
            ignored_pred.add(a)
        else:
            tp.append(iou[k])
    n_pred = int((p_ids != 0).sum()) - len(ignored_pred)
    n_gt = int(((g_ids != 0) & ~small).sum())
    return InstanceMatch(np.asarray(tp, dtype=np.float64), n_pred, n_gt)


def rand_index(pred: np.ndarray, gt: np.ndarray) -> float:
    """Share of point pairs on which ``pred`` and ``gt`` agree; 1.0 for fewer than 2 points."""
    n = len(pred)
    if n < 2:
        return 1.0
    _, _, pi, gi, counts = contingency(np.asarray(pred), np.asarray(gt))
    c2 = lambda x: (x * (x - 1) / 2.0).sum()  # noqa: E731 - pairs within each cell
    same_both = c2(counts.astype(np.float64))
    same_pred = c2(np.bincount(pi, weights=counts).astype(np.float64))
    same_gt = c2(np.bincount(gi, weights=counts).astype(np.float64))
    total = n * (n - 1) / 2.0
    agree = total + 2 * same_both - same_pred - same_gt
    return float(agree / total)


@dataclass(frozen=True)
class BinaryCounts:
    """Pooled counts of a binary mask against ground truth."""

    tp: int = 0
    fp: int = 0
    fn: int = 0

    def __add__(self, o: BinaryCounts) -> BinaryCounts:
        return BinaryCounts(self.tp + o.tp, self.fp + o.fp, self.fn + o.fn)

    @property
    def iou(self) -> float:
        d = self.tp + self.fp + self.fn
        return self.tp / d if d else float("nan")

    @property
    def precision(self) -> float:
        d = self.tp + self.fp
        return self.tp / d if d else float("nan")

    @property
    def recall(self) -> float:
        d = self.tp + self.fn
        return self.tp / d if d else float("nan")


def binary_counts(pred: np.ndarray, gt: np.ndarray) -> BinaryCounts:
    pred, gt = np.asarray(pred, bool), np.asarray(gt, bool)
    return BinaryCounts(int((pred & gt).sum()), int((pred & ~gt).sum()), int((~pred & gt).sum()))


def iou_matrix(pred: np.ndarray, gt: np.ndarray):
    """IoU of every predicted segment with every ground-truth object, label 0 excluded.

    Returns ``(pred_ids (P,), gt_ids (G,), gt_sizes (G,), iou (P, G))``; sizes count all
    points of a label (also those the other labeling calls 0).
    """
    pred, gt = np.asarray(pred).ravel(), np.asarray(gt).ravel()
    if pred.shape != gt.shape:
        raise InputError("iou_matrix", f"pred has {pred.size} points, gt has {gt.size}")
    if pred.size == 0:
        return np.zeros(0, pred.dtype), np.zeros(0, gt.dtype), np.zeros(0), np.zeros((0, 0))
    p_ids, g_ids, pi, gi, inter = contingency(pred, gt)
    p_size = np.bincount(pi, weights=inter, minlength=len(p_ids))
    g_size = np.bincount(gi, weights=inter, minlength=len(g_ids))
    iou = np.zeros((len(p_ids), len(g_ids)))
    iou[pi, gi] = inter / (p_size[pi] + g_size[gi] - inter)
    kp, kg = p_ids != 0, g_ids != 0
    return p_ids[kp], g_ids[kg], g_size[kg], iou[np.ix_(kp, kg)]


def _ap_frame(pred, scores: Mapping, gt, iou_threshold: float, min_gt_points: int):
    """COCO matching of one frame: (scores of counted predictions, their TP flags, #gt)."""
    p_ids, _, g_size, iou = iou_matrix(pred, gt)
    missing = [int(i) for i in p_ids if int(i) not in scores]
    if missing:
        raise InputError("average_precision", f"no score for predicted ids {missing[:5]}")
    conf = np.array([float(scores[int(i)]) for i in p_ids], dtype=np.float64)
    small = g_size < min_gt_points
    used = np.zeros(len(g_size), dtype=bool)
    keep = np.ones(len(p_ids), dtype=bool)
    tp = np.zeros(len(p_ids), dtype=bool)
    for k in np.argsort(-conf, kind="stable"):
        cand = (iou[k] >= iou_threshold) & ~used
        if not cand.any():
            continue
        if (cand & ~small).any():  # a counted object beats an ignored one (COCO)
            cand &= ~small
        j = int(np.argmax(np.where(cand, iou[k], -1.0)))
        used[j] = True
        tp[k] = not small[j]
        keep[k] = not small[j]
    return conf[keep], tp[keep], int((~small).sum())


def average_precision(
    frames: Sequence[tuple[np.ndarray, Mapping[int, float], np.ndarray]],
    iou_threshold: float = 0.5,
    min_gt_points: int = 50,
) -> float:
    """COCO 101-point interpolated AP of scored instance predictions, pooled over frames.

    ``frames`` holds, per frame, ``(pred_ids (N,), pred_scores {id: score}, gt_ids (N,))``
    (label 0 = none in both). Per frame, predictions in descending score each take the
    unmatched ground-truth object of highest IoU >= ``iou_threshold``, preferring objects
    with at least ``min_gt_points`` points; a prediction that takes a smaller (ignored)
    object is neither TP nor FP, and ignored objects are not counted in recall. The
    predictions of all frames are then ranked by score (ties keep frame order), the
    precision curve is made monotone from the right, and AP is its mean at the recalls
    0, 0.01, ..., 1 (0 where a recall is never reached), as OGC's ``calculate_AP`` and
    COCO. NaN when there is no counted ground-truth object.
    """
    confs, tps, n_gt = [], [], 0
    for pred, scores, gt in frames:
        c, t, n = _ap_frame(pred, scores, gt, iou_threshold, min_gt_points)
        confs.append(c)
        tps.append(t)
        n_gt += n
    if n_gt == 0:
        return float("nan")
    conf = np.concatenate(confs) if confs else np.zeros(0)
    tp = np.concatenate(tps) if tps else np.zeros(0, dtype=bool)
    if conf.size == 0:
        return 0.0
    tp = tp[np.argsort(-conf, kind="stable")]
    ctp = np.cumsum(tp)
    precision = ctp / np.arange(1, len(tp) + 1)
    recall = ctp / n_gt
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    idx = np.searchsorted(recall, np.arange(101) / 100.0, side="left")
    queried = np.where(idx < len(precision), precision[np.minimum(idx, len(tp) - 1)], 0.0)
    return float(queried.mean())


def mean_iou(pred: np.ndarray, gt: np.ndarray, min_gt_points: int = 50) -> float:
    """Per-scan mIoU with Hungarian matching (OGC, after MultiBodySync).

    Points of ground-truth objects with fewer than ``min_gt_points`` points are dropped
    first (OGC zeroes them in both labelings). Predicted segments and ground-truth objects
    (label 0 excluded in both) are matched one-to-one maximising the summed IoU
    (``scipy.optimize.linear_sum_assignment``); mIoU = sum of matched IoUs / number of
    ground-truth objects, so unmatched objects count 0. NaN when there is no object.
    """
    pred, gt = np.asarray(pred).ravel(), np.asarray(gt).ravel()
    if pred.shape != gt.shape:
        raise InputError("mean_iou", f"pred has {pred.size} points, gt has {gt.size}")
    ids, sizes = np.unique(gt, return_counts=True)
    keep = ~np.isin(gt, ids[(sizes < min_gt_points) & (ids != 0)])
    p_ids, g_ids, _, iou = iou_matrix(pred[keep], gt[keep])
    if len(g_ids) == 0:
        return float("nan")
    if len(p_ids) == 0:
        return 0.0
    from scipy.optimize import linear_sum_assignment  # here: scipy slows every import

    rows, cols = linear_sum_assignment(iou, maximize=True)
    return float(iou[rows, cols].sum() / len(g_ids))
