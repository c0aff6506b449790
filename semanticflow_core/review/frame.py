"""One frame as the review's detectors see it, and the small helpers they share.

:func:`review_inputs` turns a pair, its pseudo-labels and (optionally) the model's flow
and labels into a :class:`ReviewFrame`. Scored points are the non-ground points of the
pseudo-labels' ground mask, with valid ground-truth flow where there is ground truth (as
the labels' quality report scores them). *Segments* are connected components of voxels
of ``link_m`` (:func:`connected_segments`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .. import categories
from ..coarse.pipeline import FrameLabels
from ..data.frame import DYNAMIC_SPEED_MPS, FramePair
from ..errors import InputError
from ..eval.flow import META_CLASSES
from ..eval.objects import dynamic_objects
from ..eval.segmentation import contingency
from ..geometry import transform_points
from .report import ReviewEntry, severity


@dataclass(frozen=True)
class ReviewFrame:
    """What the detectors look at on frame t (all arrays over its N points).

    Attributes:
        index, timestamp_ns: the frame.
        points: (N, 3) float32 in the ego frame.
        scored: (N,) bool, the points reviewed (module docstring).
        psi: (N,) bool coarse ψ; cluster: (N,) int cluster ids (0 = none).
        gt_dynamic: (N,) bool ground-truth dynamic; None without ground truth.
        gt_objects: (N,) int moving ground-truth objects (0 elsewhere); None without.
        gt_instance: (N,) int every ground-truth instance (0 = background); None without.
        gt_category: (N,) int AV2 category index (0 = none); None without.
        gt_speed: (N,) ground-truth residual speed (m/s); None without.
        epe: (N,) ‖predicted − ground-truth flow‖ (m); None without both.
        pred_dynamic: (N,) bool predicted residual speed ≥ 0.5 m/s; None without --pred.
        pred_speed: (N,) predicted residual speed (m/s); None without predictions.
        pred_label: (N,) int predicted mask labels (0 = static); None without.
        pred_track: (N,) int the prediction's track ids (``infer`` writes them; 0 = none);
            None without, or for a file older than the tracks.
    """

    index: int
    timestamp_ns: int
    points: np.ndarray
    scored: np.ndarray
    psi: np.ndarray
    cluster: np.ndarray
    gt_dynamic: np.ndarray | None = None
    gt_objects: np.ndarray | None = None
    gt_instance: np.ndarray | None = None
    gt_category: np.ndarray | None = None
    gt_speed: np.ndarray | None = None
    epe: np.ndarray | None = None
    pred_dynamic: np.ndarray | None = None
    pred_speed: np.ndarray | None = None
    pred_label: np.ndarray | None = None
    pred_track: np.ndarray | None = None

    @property
    def has_gt(self) -> bool:
        return self.gt_dynamic is not None

    @property
    def has_pred(self) -> bool:
        return self.pred_label is not None


def review_inputs(
    index: int,
    pair: FramePair,
    labels: FrameLabels,
    pred_flow: np.ndarray | None = None,
    pred_label: np.ndarray | None = None,
    pred_ego: np.ndarray | None = None,
    pred_track: np.ndarray | None = None,
) -> ReviewFrame:
    """The arrays of frame t. The predicted residual is taken against the ground-truth
    ego motion when there is ground truth (as ``semanticflow eval``), else against the
    ego motion the model used (``pred_ego``), else the labels' estimate, else the poses'."""
    f = pair.frame0
    n = f.num_points
    if len(labels.dufo) != n:
        raise InputError("review", f"frame {index}: {len(labels.dufo)} labels for {n} points")
    ground = labels.ground.astype(bool)
    gt = f.flow is not None and pair.ego_motion is not None
    dt = pair.dt_s
    kw: dict = {}
    if gt:
        valid = f.valid_flow_mask()
        scored = valid & ~ground
        ego = pair.ego_flow()
        kw["gt_speed"] = np.linalg.norm(f.flow - ego, axis=1) / dt
        kw["gt_dynamic"] = pair.dynamic_mask() & valid
        kw["gt_objects"] = dynamic_objects(pair)
        inst = f.instance_id if f.instance_id is not None else np.zeros(n, np.int32)
        kw["gt_instance"] = inst.astype(np.int64)
        cat = f.category if f.category is not None else np.zeros(n, np.uint8)
        kw["gt_category"] = cat.astype(np.int64)
    else:
        scored = ~ground
    if pred_flow is not None:
        if gt:
            em = pair.ego_motion
        else:
            em = next(
                (m for m in (pred_ego, labels.ego_motion, pair.ego_motion) if m is not None), None
            )
            if em is None:
                raise InputError("review", f"frame {index}: no ego motion to compare flow with")
        assert em is not None  # a pair with ground truth has its ego motion
        speed = np.linalg.norm(pred_flow - (transform_points(em, f.points) - f.points), axis=1)
        kw["pred_speed"] = speed / dt
        kw["pred_dynamic"] = kw["pred_speed"] >= DYNAMIC_SPEED_MPS
        kw["pred_label"] = np.asarray(pred_label, np.int64)
        if pred_track is not None:
            kw["pred_track"] = np.asarray(pred_track, np.int64)
        if gt:
            kw["epe"] = np.linalg.norm(pred_flow - f.flow, axis=1)
    return ReviewFrame(
        index,
        f.timestamp_ns,
        f.points,
        scored,
        labels.dufo.astype(bool),
        labels.cluster.astype(np.int64),
        **kw,
    )


# -- helpers -------------------------------------------------------------------------


def describe_instance(x: ReviewFrame, inst: int, idx: np.ndarray) -> str:
    """A ground-truth instance in words, as a developer names it: "parked regular vehicle
    70", "standing pedestrian 12", "static bollard 3", "moving bicyclist 5" (by its
    points among ``idx``: their main category, and whether most of them move)."""
    assert x.gt_instance is not None and x.gt_dynamic is not None  # (x.has_gt)
    own = idx[x.gt_instance[idx] == inst]
    c = dominant(x.gt_category[own]) if x.gt_category is not None else 0
    moving = bool(x.gt_dynamic[own].mean() > 0.5) if len(own) else False
    if c == 0:
        return f"{'moving' if moving else 'static'} ground-truth instance {inst}"
    name = categories.name_of(c)
    still = "parked" if name in _PARKED else "standing" if name in _STANDING else "static"
    return f"{'moving' if moving else still} {name.lower().replace('_', ' ')} {inst}"


_PARKED = {*META_CLASSES["CAR"], *META_CLASSES["OTHER_VEHICLES"], "BICYCLE", "MOTORCYCLE",
           "WHEELED_DEVICE"}  # fmt: skip
_STANDING = {*META_CLASSES["PEDESTRIAN"], "BICYCLIST", "MOTORCYCLIST", "WHEELED_RIDER"}


def connected_segments(points: np.ndarray, mask: np.ndarray, link_m: float) -> np.ndarray:
    """(N,) int64 segment ids (1..K) of the points in ``mask``, 0 elsewhere.

    The points are binned into voxels of ``link_m``; occupied voxels that touch (26
    neighbours) are connected. Points closer than ``link_m`` always share a segment.
    """
    out = np.zeros(len(points), np.int64)
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return out
    keys = np.floor(points[idx] / link_m).astype(np.int64)
    vox, inv = np.unique(keys, axis=0, return_inverse=True)
    lo, span = vox.min(0) - 1, vox.max(0) - vox.min(0) + 3
    code = lambda k: ((k[:, 0] - lo[0]) * span[1] + k[:, 1] - lo[1]) * span[2] + k[:, 2] - lo[2]  # noqa: E731
    c = code(vox)  # increasing: np.unique sorts rows lexicographically
    rows, cols = [np.arange(len(vox))], [np.arange(len(vox))]
    offsets = np.array([(a, b, d) for a in (-1, 0, 1) for b in (-1, 0, 1) for d in (-1, 0, 1)])
    for off in offsets[14:]:  # the 13 "forward" neighbours; the graph is undirected
        cn = code(vox + off)
        j = np.minimum(np.searchsorted(c, cn), len(c) - 1)
        hit = c[j] == cn
        rows.append(np.flatnonzero(hit))
        cols.append(j[hit])
    r, q = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, q)), shape=(len(vox), len(vox)))
    _, comp = connected_components(graph, directed=False)
    out[idx] = comp[inv.ravel()] + 1
    return out


def groups(ids: np.ndarray, mask: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """``(id, point indices)`` of every id > 0 among the points in ``mask``."""
    idx = np.flatnonzero(mask & (ids > 0))
    if len(idx) == 0:
        return []
    idx = idx[np.argsort(ids[idx], kind="stable")]
    u, start = np.unique(ids[idx], return_index=True)
    return list(zip(u.tolist(), np.split(idx, start[1:]), strict=True))


def dominant(ids: np.ndarray) -> int:
    u, k = np.unique(ids, return_counts=True)
    return int(u[np.argmax(k)]) if len(u) else 0


def make_entry(x, kind, source, oid, group, affected, badness, reason, details) -> ReviewEntry:
    """An entry over ``group`` (indices) of which ``affected`` are wrong."""
    c = x.points[group].mean(axis=0)
    details = {"range_m": float(np.hypot(c[0], c[1])), "group_points": len(group), **details}
    n = len(affected)
    return ReviewEntry(
        x.index, x.timestamp_ns, kind, source, int(oid), n, severity(badness, n),
        float(badness), reason, (float(c[0]), float(c[1]), float(c[2])), details,
        group.astype(np.int32), affected.astype(np.int32),
    )  # fmt: skip


def where(x: ReviewFrame, group: np.ndarray) -> str:
    p = x.points[group]
    ext = np.ptp(p[:, :2], axis=0)
    c = p.mean(axis=0)
    return f"{ext[0]:.1f} × {ext[1]:.1f} m, {np.hypot(c[0], c[1]):.1f} m away"


def pct(share: float) -> str:
    return f"{100 * share:.0f}%"


@dataclass(frozen=True)
class Overlap:
    """Two labelings over the scored points (from :func:`.segmentation.contingency`):
    every pair of ids, both > 0, that shares points, with its count and IoU, and the
    size of every id."""

    ref: np.ndarray
    cand: np.ndarray
    count: np.ndarray
    iou: np.ndarray
    ref_size: dict[int, int]
    cand_size: dict[int, int]


def overlap(ref: np.ndarray, cand: np.ndarray, mask: np.ndarray) -> Overlap:
    r_ids, c_ids, ri, ci, count = contingency(ref[mask], cand[mask])
    r_size = np.bincount(ri, weights=count, minlength=len(r_ids)).astype(np.int64)
    c_size = np.bincount(ci, weights=count, minlength=len(c_ids)).astype(np.int64)
    keep = (r_ids[ri] > 0) & (c_ids[ci] > 0)
    ri, ci, count = ri[keep], ci[keep], count[keep]
    iou = count / (r_size[ri] + c_size[ci] - count)
    sizes = lambda ids, n: dict(zip(ids.tolist(), n.tolist(), strict=True))  # noqa: E731
    return Overlap(r_ids[ri], c_ids[ci], count, iou, sizes(r_ids, r_size), sizes(c_ids, c_size))


def split_pieces(ov: Overlap, min_share: float, min_size: int):
    """Reference ids (≥ ``min_size`` points) covered by ≥ 2 candidate ids that each hold
    ≥ ``min_share`` of it: ``(ref id, [(cand id, count)] largest first, best IoU)``."""
    for r in np.unique(ov.ref).tolist():
        size = ov.ref_size[r]
        rows = np.flatnonzero(ov.ref == r)
        big = rows[ov.count[rows] >= min_share * size]
        if size >= min_size and len(big) >= 2:
            big = big[np.argsort(-ov.count[big], kind="stable")]
            pieces = list(zip(ov.cand[big].tolist(), ov.count[big].tolist(), strict=True))
            yield r, pieces, float(ov.iou[rows].max())


def merged_parts(ov: Overlap, min_share: float, min_size: int):
    """Candidate ids covering ≥ 2 reference ids (each ≥ ``min_size`` points) with ≥
    ``min_share`` of each one's points: ``(cand id, [(ref id, count, share of the
    reference)] largest first)``."""
    ref_size = np.array([ov.ref_size[r] for r in ov.ref.tolist()], np.int64)
    for c in np.unique(ov.cand).tolist():
        rows = np.flatnonzero(ov.cand == c)
        ok = rows[(ref_size[rows] >= min_size) & (ov.count[rows] >= min_share * ref_size[rows])]
        if len(ok) >= 2:
            ok = ok[np.argsort(-ov.count[ok], kind="stable")]
            share = ov.count[ok] / ref_size[ok]
            yield (
                c,
                list(zip(ov.ref[ok].tolist(), ov.count[ok].tolist(), share.tolist(), strict=True)),
            )


def members(mask: np.ndarray, ids: np.ndarray, keep: list[int]) -> np.ndarray:
    """Indices of the points in ``mask`` whose id is in ``keep``."""
    return np.flatnonzero(mask & np.isin(ids, keep))
