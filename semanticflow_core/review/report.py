"""Label-failure review: where the pseudo-labels or the predictions fail most, ranked.

This module holds the review's config, its typed results and the scoring; the failure
detectors are in :mod:`.review_kinds` (pure, one frame at a time) and the scene-level
orchestration (reading scene, labels and predictions files) in :mod:`.review_scene`.

**Kinds.** With ground truth, each *source* (``labels``: ψ and the clusters;
``pred``: the model's flow and labels) is checked against it:

* ``missed`` — a moving ground-truth object (:func:`~.objects.dynamic_objects`) most of
  whose points are not dynamic in the source (not in ψ / predicted residual flow below
  0.5 m/s).
* ``false_dynamic`` — a connected segment of points the source calls dynamic, most of
  them static in the ground truth (a wall, a parked car).
* ``split`` — one moving object covered by two or more clusters (segments), each
  holding a substantial share of it.
* ``merged`` — one cluster (segment) covering two or more moving objects, each with a
  substantial share of its points in it.
* ``flow_outlier`` (``pred`` only) — a moving object whose predicted flow has a mean
  end-point error above the threshold, or a connected group of other points with EPE
  above it.

Without ground truth the model's predictions are compared with the pseudo-labels
(source ``pred-vs-labels``; every reason says there is no ground truth):

* ``disagree_dynamic`` — a ψ cluster the model's mask head labels static (class 0), or
  a predicted segment (label > 0) ψ calls static.
* ``disagree_instance`` — a ψ cluster split over several predicted segments, or a
  predicted segment covering several ψ clusters.
* ``disagree_flow`` — a connected ψ segment the model's flow does not move (residual
  below 0.5 m/s), or a connected group the model's flow moves that ψ calls static.

**Scoring.** Every entry has a *badness* b in [0, 1] and a count a of *affected*
points (the points that are wrong), and

    severity = b · log2(1 + a)

* b is the share missed (``missed``), the static share of the segment
  (``false_dynamic``), the share of the object in its other substantial pieces besides
  the largest (``split``), the share of the cluster in its other objects besides the
  largest (``merged``), min(1, mean EPE / ``epe_severe_m``) (``flow_outlier``), or the
  disagreeing share (``disagree_*``; for ``disagree_instance`` as split and merged).
* a is the missed points, the static points, the points in those other pieces or
  objects, the points with EPE above the threshold, or the disagreeing points.

The logarithm damps point density, so an entirely missed 100-point pedestrian far away
(6.7) still ranks near an entirely missed 2000-point car next to the ego (11.0), and
above half of a 100-point object split off (0.5 · log2(51) = 2.8). A frame's score is
the sum of its entries' severities.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..config import Config, param
from ..errors import InputError

#: Kinds checked against ground truth, then those of the no-ground-truth comparison.
GT_KINDS = ("missed", "false_dynamic", "split", "merged", "flow_outlier")
NO_GT_KINDS = ("disagree_dynamic", "disagree_instance", "disagree_flow")
#: The A/B kinds (:mod:`.compare`): B worse than A, better, or (no ground truth) different.
COMPARE_KINDS = ("worse", "better", "differs")
KINDS = GT_KINDS + NO_GT_KINDS + COMPARE_KINDS
#: What an entry is about: the pseudo-labels, the predictions (both against ground truth),
#: or the predictions against the pseudo-labels (no ground truth).
SOURCES = ("labels", "pred", "pred-vs-labels", "B-vs-A")


@dataclass(frozen=True)
class ReviewConfig(Config):
    """Thresholds of the review (module docstring: what each kind means)."""

    min_points: int = param(
        20, "entries with fewer affected points than this are left out", lo=1, hi=10000, step=1
    )
    min_gt_points: int = param(
        50,
        "ground-truth objects (and, without ground truth, clusters) with fewer points are "
        "ignored, as the segmentation metrics do",
        lo=1,
        hi=10000,
        step=1,
    )
    missed_share: float = param(
        0.5,
        "a moving object is missed when at least this share of its points is not dynamic",
        lo=0.0,
        hi=1.0,
        step=0.05,
        lo_open=True,
    )
    false_dynamic_share: float = param(
        0.5,
        "a dynamic segment is background taken for dynamic when at least this share of it "
        "is static in the ground truth",
        lo=0.0,
        hi=1.0,
        step=0.05,
        lo_open=True,
    )
    split_min_share: float = param(
        0.2,
        "split: each of two or more clusters holds at least this share of the object",
        lo=0.0,
        hi=0.5,
        step=0.05,
        lo_open=True,
    )
    merge_min_share: float = param(
        0.2,
        "merged: each of two or more objects has at least this share of its points in the cluster",
        lo=0.0,
        hi=1.0,
        step=0.05,
        lo_open=True,
    )
    link_m: float = param(
        0.5,
        "segments are connected components of occupied voxels of this size (26 "
        "neighbours): points closer than this always share a segment (m)",
        lo=0.05,
        hi=5.0,
        step=0.05,
    )
    epe_threshold_m: float = param(
        0.3,
        "flow outlier: mean end-point error of an object, or per-point EPE of a group, "
        "above this (m per frame)",
        lo=0.01,
        hi=5.0,
        step=0.01,
    )
    epe_severe_m: float = param(
        1.0,
        "a flow outlier's badness reaches 1 at this mean EPE (m)",
        lo=0.01,
        hi=10.0,
        step=0.05,
    )
    disagree_share: float = param(
        0.5,
        "without ground truth: a cluster or segment disagrees when at least this share "
        "of its points disagrees",
        lo=0.0,
        hi=1.0,
        step=0.05,
        lo_open=True,
    )

    compare_delta_m: float = param(
        0.05,
        "A/B (review --compare): an object is listed when B's mean EPE on it is worse (or, "
        "with --improved, better) than A's by more than this; without ground truth, where "
        "the two flows differ by more (m)",
        lo=0.0,
        hi=5.0,
        step=0.01,
        lo_open=True,
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.epe_severe_m < self.epe_threshold_m:
            raise InputError(
                "ReviewConfig.epe_severe_m",
                f"must be >= epe_threshold_m ({self.epe_threshold_m}), got {self.epe_severe_m}",
            )


def severity(badness: float, affected: int) -> float:
    """``badness · log2(1 + affected)`` (module docstring)."""
    return float(np.clip(badness, 0.0, 1.0) * math.log2(1 + max(int(affected), 0)))


@dataclass(frozen=True, eq=False)  # holds arrays: compared and hashed by identity
class ReviewEntry:
    """One failure on one frame.

    Attributes:
        frame: the frame's index in the scene.
        timestamp_ns: its timestamp.
        kind: one of :data:`KINDS`.
        source: one of :data:`SOURCES`.
        object_id: the ground-truth object id (``missed``, ``split``, ``flow_outlier``
            on an object), the cluster or predicted label id (``merged``, the
            ``disagree_*`` kinds), or the dominant cluster / label / GT instance of a
            segment (``false_dynamic``, ``flow_outlier`` off objects; 0 = none).
        points: the affected points (the ones that are wrong).
        severity: ``badness · log2(1 + points)``.
        badness: in [0, 1] (module docstring).
        reason: why the entry is here, in plain words with numbers.
        centroid: (x, y, z) mean of the entry's points in the ego frame (m).
        details: the numbers behind the reason (shares, speed, EPE, range, ids).
        indices: (K,) int32 indices of all the entry's points in frame t.
        affected: (points,) int32 indices of the affected points among them.
    """

    frame: int
    timestamp_ns: int
    kind: str
    source: str
    object_id: int
    points: int
    severity: float
    badness: float
    reason: str
    centroid: tuple[float, float, float]
    details: Mapping[str, float | int | str] = field(default_factory=dict)
    indices: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32), repr=False)
    affected: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32), repr=False)

    def to_json(self) -> dict:
        """JSON-ready dict (the point indices are left out)."""
        return {
            "frame": self.frame,
            "timestamp_ns": self.timestamp_ns,
            "kind": self.kind,
            "source": self.source,
            "id": self.object_id,
            "points": self.points,
            "severity": round(self.severity, 4),
            "badness": round(self.badness, 4),
            "reason": self.reason,
            "centroid": [round(float(c), 3) for c in self.centroid],
            "details": {k: _plain(v) for k, v in self.details.items()},
        }


@dataclass(frozen=True)
class FrameSummary:
    """One frame's part of the ranking: score = sum of its entries' severities."""

    frame: int
    timestamp_ns: int
    score: float
    entries: int
    counts: Mapping[str, int]
    ground_truth: bool

    def to_json(self) -> dict:
        return {
            "frame": self.frame,
            "timestamp_ns": self.timestamp_ns,
            "score": round(self.score, 4),
            "entries": self.entries,
            "counts": dict(self.counts),
            "ground_truth": self.ground_truth,
        }


def object_key(e: ReviewEntry) -> tuple:
    """What an entry is about, the same across frames: (kind, source, ground-truth
    instance) where one is known (ground-truth ids are the scene's, so they hold from
    frame to frame; cluster and predicted ids do not), else the entry alone."""
    by_gt = e.kind in GT_KINDS or e.kind in ("worse", "better")
    gt = e.details.get("gt_instance", e.object_id) if by_gt else 0
    if e.kind == "merged" or not gt:
        return ("entry", id(e))
    return (e.kind, e.source, int(gt))


@dataclass(frozen=True)
class ObjectEntries:
    """One failure of one object over the frames it shows in.

    Attributes:
        entries: its entries, most severe first (``entries[0]`` speaks for it).
        frames: the frames they are on, in order.
        severity: the most severe entry's (so the object ranks where its worst frame would).
    """

    entries: tuple[ReviewEntry, ...]

    @property
    def first(self) -> ReviewEntry:
        return self.entries[0]

    @property
    def frames(self) -> tuple[int, ...]:
        return tuple(sorted({e.frame for e in self.entries}))

    @property
    def severity(self) -> float:
        return self.first.severity


@dataclass(frozen=True)
class ReviewReport:
    """The ranked review of a scene.

    Attributes:
        scene: the scene file.
        labels: where the pseudo-labels came from (a file, or 'computed ...').
        pred: the predictions file, or None (with ``compare``: model A's).
        config: the thresholds used.
        entries: every entry, most severe first.
        frames: every reviewed frame, highest score first (frames without entries too).
        compare: model B's predictions file in an A/B review (:mod:`.compare`), else None.
    """

    scene: str
    labels: str
    pred: str | None
    config: ReviewConfig
    entries: tuple[ReviewEntry, ...]
    frames: tuple[FrameSummary, ...]
    compare: str | None = None

    def top(self, n: int) -> tuple[ReviewEntry, ...]:
        return self.entries[: max(n, 0)]

    def top_objects(self, n: int) -> tuple[ObjectEntries, ...]:
        """The ``n`` worst failures with one row per object: an object missed in six
        frames is one row with six frames, not ranks 1 to 6."""
        groups: dict[tuple, list[ReviewEntry]] = {}
        for e in self.entries:  # most severe first, so each group's first entry is its worst
            groups.setdefault(object_key(e), []).append(e)
        return tuple(ObjectEntries(tuple(g)) for g in groups.values())[: max(n, 0)]

    def to_json(self) -> dict:
        return {
            "scene": self.scene,
            "labels": self.labels,
            "pred": self.pred,
            "compare": self.compare,
            "config": self.config.to_dict(),
            "scoring": "severity = badness * log2(1 + affected points); frame score = sum",
            "entries": [e.to_json() for e in self.entries],
            "frames": [f.to_json() for f in self.frames],
        }


def rank(
    entries: list[ReviewEntry],
    reviewed: list[tuple[int, int, bool]],
    scene: str,
    labels: str,
    pred: str | None,
    config: ReviewConfig,
    compare: str | None = None,
) -> ReviewReport:
    """Sort entries by severity (ties: frame, kind, id) and score every reviewed frame.

    ``reviewed`` lists ``(frame, timestamp_ns, has ground truth)`` of every frame looked
    at, so a frame without failures shows with score 0.
    """
    ordered = sorted(entries, key=lambda e: (-e.severity, e.frame, e.kind, e.object_id))
    frames = []
    for i, ts, gt in reviewed:
        mine = [e for e in ordered if e.frame == i]
        counts: dict[str, int] = {}
        for e in mine:
            counts[e.kind] = counts.get(e.kind, 0) + 1
        frames.append(FrameSummary(i, ts, sum(e.severity for e in mine), len(mine), counts, gt))
    frames.sort(key=lambda f: (-f.score, f.frame))
    return ReviewReport(scene, labels, pred, config, tuple(ordered), tuple(frames), compare)


def _plain(v):
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float):
        return None if not math.isfinite(v) else round(v, 4)
    return v
