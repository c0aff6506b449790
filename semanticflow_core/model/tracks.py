"""Instances over time: one track id per object across a sequence, from the flow.

SemanticFlow segments each frame on its own: the instance ids of t and t+1 have nothing to
do with each other. The flow says where every point of t is at t+1, so it links them:
each track's points at t, moved by their predicted flow, land on its instance of t+1
(p + F is in t+1's coordinates). Frame by frame:

1. every live track's points are moved into the new frame (by their flow for a track
   seen in the last frame; a track missed for a frame or two moves on by the ego motion
   and its last residual displacement, as constant velocity);
2. a track's moved points land on a new instance when within ``match_m`` of its points;
   tracks and instances are paired by the Hungarian algorithm on the IoU of the two
   (hits over the union), a pair refused when under ``min_overlap`` of the track's points
   land on the instance;
3. a paired instance takes the track's id; an unpaired one starts a new track; a track
   unpaired for more than ``max_gap`` frames ends;
4. where two or more tracks land on one instance with ``merge_share`` of their points
   and nowhere more (two objects the decoding made one, as a car passing another), the
   instance's points go each to the track whose moved points lie nearest: each object
   keeps its track through the merge, which no centroid can do.

The baseline (:func:`centroid_tracks`) does the same without the flow: each instance's
centroid is carried into the next frame by the ego motion alone and paired with the
nearest new centroid within ``max_centroid_m``. ``eval`` scores both (LSTQ's S_assoc and
id switches, :mod:`..eval.tracking`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from ..config import Config, param
from ..geometry import transform_points


@dataclass(frozen=True)
class TrackingConfig(Config):
    """How instances are linked into tracks."""

    match_m: float = param(
        0.5, "a moved point lands on an instance within this distance of its points (m)",
        lo=0.01, hi=10.0,
    )  # fmt: skip
    min_overlap: float = param(
        0.3, "the least share of a track's moved points on an instance to pair them",
        lo=0.0, hi=1.0, lo_open=True,
    )  # fmt: skip
    max_gap: int = param(2, "frames a track may go unseen and come back", lo=0, hi=100)
    merge_share: float = param(
        0.5,
        "two or more tracks landing with this share of their points on one instance (and "
        "nowhere more) split it between them: a merge of the decoding",
        lo=0.0, hi=1.0, lo_open=True,
    )  # fmt: skip
    max_centroid_m: float = param(
        3.0, "the centroid baseline: the farthest a centroid may land from its next (m)",
        lo=0.01, hi=100.0,
    )  # fmt: skip


@dataclass(frozen=True)
class FrameInstances:
    """One frame's instances as tracking reads them: the points of t, their predicted
    flow to t+1, the instance ids (0 = none), the ego motion t -> t+1 and the interval."""

    points: np.ndarray  # (N, 3)
    flow: np.ndarray  # (N, 3), p + F in t+1's coordinates
    instance: np.ndarray  # (N,) int
    ego_motion: np.ndarray  # (4, 4)
    dt_s: float


@dataclass
class _Track:
    id: int
    moved: np.ndarray  # (M, 3): its points carried into the next frame's coordinates
    residual: np.ndarray  # (3,) its last displacement beyond the ego's, per frame
    last: int  # the last frame index it was seen in
    frames: list[int] = field(default_factory=list)
    points: list[int] = field(default_factory=list)
    speeds: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class TrackSummary:
    """One track: the frames it is seen in, its point count in each, its mean speed."""

    id: int
    frames: tuple[int, ...]
    points: tuple[int, ...]
    mean_speed_mps: float

    def to_json(self) -> dict:
        return {"id": self.id, "frames": list(self.frames), "points": list(self.points),
                "mean_speed_mps": self.mean_speed_mps}  # fmt: skip


@dataclass(frozen=True)
class Tracks:
    """Per frame, (N,) int32 track ids (0 = no track), and every track's summary."""

    ids: list[np.ndarray]
    tracks: tuple[TrackSummary, ...]


def flow_tracks(frames: list[FrameInstances], cfg: TrackingConfig = TrackingConfig()) -> Tracks:
    """Track ids over ``frames`` (consecutive pairs of one scene) by the flow (module
    docstring)."""
    tracker = Tracker(cfg)
    return Tracks([tracker.step(fr) for fr in frames], tracker.summary())


def centroid_tracks(frames: list[FrameInstances], cfg: TrackingConfig = TrackingConfig()) -> Tracks:
    """The baseline: nearest centroids carried by the ego motion alone."""
    tracker = Tracker(cfg, by_flow=False)
    return Tracks([tracker.step(fr) for fr in frames], tracker.summary())


class Tracker:
    """The linking of the module docstring, one frame at a time (``infer`` writes each
    frame's ids as it goes); ``by_flow=False`` is the centroid baseline."""

    def __init__(self, cfg: TrackingConfig = TrackingConfig(), by_flow: bool = True):
        self.cfg, self.by_flow = cfg, by_flow
        self.live: list[_Track] = []
        self.done: list[_Track] = []
        self.t = 0
        self.next_id = 1

    def step(self, fr: FrameInstances) -> np.ndarray:
        """(N,) int32 track ids of the next frame's points (0 = no track)."""
        cfg, t, live = self.cfg, self.t, self.live
        ids = np.zeros(len(fr.points), np.int32)
        labels = [int(k) for k in np.unique(fr.instance[fr.instance > 0])]
        members = [np.flatnonzero(fr.instance == k) for k in labels]
        parts: list[tuple[int | None, np.ndarray]] = []  # (track index or new, points)
        if self.by_flow:
            iou, share = _overlaps(live, fr.points, members, cfg.match_m, cfg.min_overlap)
            merged = _merged(share, cfg.merge_share)
            for k, tracks in merged.items():  # one instance, several tracks landing whole
                parts += _split(fr.points[members[k]], members[k], [live[j] for j in tracks],
                                tracks)  # fmt: skip
            taken = {j for js in merged.values() for j in js}
            iou[list(taken), :] = 0.0
            iou[:, list(merged)] = 0.0
            score = iou
        else:
            merged = {}
            score = _closeness(live, fr.points, members, cfg.max_centroid_m)
        paired: dict[int, int] = {}  # instance index -> track index
        if score.size:
            rows, cols = linear_sum_assignment(-score)
            paired = {int(c): int(r) for r, c in zip(rows, cols, strict=True) if score[r, c] > 0}
        parts += [(paired.get(k), idx) for k, idx in enumerate(members) if k not in merged]
        seen: set[int] = set()
        for j_or_new, idx in parts:
            if j_or_new is None:
                live.append(_Track(self.next_id, np.zeros((0, 3)), np.zeros(3), t))
                self.next_id += 1
                j = len(live) - 1
            else:
                j = j_or_new
            tr = live[j]
            seen.add(j)
            ids[idx] = tr.id
            res = _residual(fr, idx)
            tr.moved = (
                (fr.points[idx] + fr.flow[idx]).astype(np.float64)
                if self.by_flow
                else transform_points(fr.ego_motion, fr.points[idx].mean(0, keepdims=True))
            )
            tr.residual, tr.last = res, t
            tr.frames.append(t)
            tr.points.append(len(idx))
            tr.speeds.append(float(np.linalg.norm(res)) / fr.dt_s)
        keep = []
        for j, tr in enumerate(live):
            if j in seen:
                keep.append(tr)
            elif t - tr.last <= cfg.max_gap:  # unseen: carried on by ego and its own motion
                own = tr.residual if self.by_flow else 0.0
                tr.moved = transform_points(fr.ego_motion, tr.moved) + own
                keep.append(tr)
            else:
                self.done.append(tr)
        self.live = keep
        self.t += 1
        return ids

    def summary(self) -> tuple[TrackSummary, ...]:
        """Every track so far, by id."""
        return tuple(
            TrackSummary(tr.id, tuple(tr.frames), tuple(tr.points), float(np.mean(tr.speeds)))
            for tr in sorted(self.done + self.live, key=lambda tr: tr.id)
        )


def _residual(fr: FrameInstances, idx: np.ndarray) -> np.ndarray:
    """(3,) an instance's mean displacement beyond the ego's over one frame."""
    p = fr.points[idx].astype(np.float64)
    return (p + fr.flow[idx] - transform_points(fr.ego_motion, p)).mean(0)


def _overlaps(
    live: list[_Track], points: np.ndarray, members: list[np.ndarray], match_m: float,
    min_share: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(tracks, instances) twice: the IoU of each track's moved points and each instance
    (hits / (track + instance − hits); 0 where fewer than ``min_share`` of the track's
    points land on it), and that share itself. The IoU pairs them, not the share: the
    track of the instance's size, not any track that lands on it, should take it."""
    iou = np.zeros((len(live), len(members)))
    share = np.zeros_like(iou)
    if not live or not members:
        return iou, share
    on = np.concatenate(members)
    owner = np.concatenate([np.full(len(m), k) for k, m in enumerate(members)])
    size = np.array([len(m) for m in members], np.float64)
    tree = cKDTree(points[on])
    for j, tr in enumerate(live):
        if not len(tr.moved):
            continue
        d, nn = tree.query(tr.moved, distance_upper_bound=match_m)
        hits = np.bincount(owner[nn[np.isfinite(d)]], minlength=len(members)).astype(float)
        share[j] = hits / len(tr.moved)
        iou[j] = np.where(share[j] >= min_share, hits / (len(tr.moved) + size - hits), 0.0)
    return iou, share


def _merged(share: np.ndarray, least: float) -> dict[int, list[int]]:
    """Instance index -> the tracks (two or more) that land on it with at least ``least``
    of their points and land nowhere more: two objects the decoding made one."""
    out: dict[int, list[int]] = {}
    if not share.size:
        return out
    best = share.argmax(axis=1)
    for j in range(len(share)):
        k = int(best[j])
        if share[j, k] >= least:
            out.setdefault(k, []).append(j)
    return {k: js for k, js in out.items() if len(js) >= 2}


def _split(
    pts: np.ndarray, idx: np.ndarray, tracks: list[_Track], which: list[int]
) -> list[tuple[int | None, np.ndarray]]:
    """A merged instance's points, each to the track whose moved points lie nearest."""
    moved = np.concatenate([tr.moved for tr in tracks])
    owner = np.concatenate([np.full(len(tr.moved), n) for n, tr in enumerate(tracks)])
    nearest = owner[cKDTree(moved).query(pts)[1]]
    return [(which[n], idx[nearest == n]) for n in range(len(tracks)) if (nearest == n).any()]


def _closeness(
    live: list[_Track], points: np.ndarray, members: list[np.ndarray], max_m: float
) -> np.ndarray:
    """(tracks, instances): max_m minus the centroid distance, 0 beyond max_m."""
    score = np.zeros((len(live), len(members)))
    if not live or not members:
        return score
    centres = np.array([points[m].mean(0) for m in members])
    for j, tr in enumerate(live):
        d = np.linalg.norm(centres - tr.moved.mean(0), axis=1)
        score[j] = np.where(d <= max_m, max_m - d, 0.0)
    return score
