"""Failures as object tracks: one frame's review entries linked over consecutive frames.

A reviewer's unit is an object that goes wrong for a stretch of frames ("the cyclist
behind the bus is missed in frames 12–19"), not eight rows of one car. Each entry gets
its :class:`EntryFacts` (what it is about, in the frame it was found on, see
:func:`entry_facts`), then :func:`build_tracks` groups them:

* **By ground-truth id** where the scene has one (the simulator's and AV2's
  ``flow_instance_id``): ``missed``, ``split``, ``flow_outlier`` on an object and the
  A/B kinds by the object's id; ``false_dynamic`` by the ground-truth instance of its
  static points (a parked car); ``merged`` by the two largest moving objects in the
  cluster ("gt:3+7"). Entries of one (kind, source, id) whose frames are at most
  ``max_gap`` frames apart form one track.
* **By the model's own tracks** where no ground-truth id names the entry and it is about
  a prediction whose file has tracks (``infer`` writes them, :mod:`..model.tracks`): the
  track holding at least half of its points ("track:ID"), runs split as above.
* **By linking** otherwise (no ground truth, or a false-dynamic segment of background;
  labels and prediction files older than the tracks):
  an entry at t continues a track of the same kind, source and side whose entry at t−1,
  moved by its points' mean flow (ground truth, else predicted, else the ego flow: in
  frame t's coordinates by the flow convention), lands within ``link_radius_m`` of the
  entry's centroid; pairs are taken nearest first, one entry per track and frame.

A track's severity is its worst entry's times ``log2(1 + frames affected)``: an object
wrong in 7 frames ranks as its worst frame would at 3×, one wrong in 1 frame at 1×.
Tracks where the model moves points the coarse stage calls static (no ground truth:
``disagree_dynamic`` of a predicted segment, ``disagree_flow`` where the model moves
ψ-static points) are *tier 0* and rank first, the largest first: on real sweeps they are
the failures that matter most (a wall or a parked car the model sets moving).

A track's id is stable across re-runs on the same files: a hash of the scene file name,
the kind, the track key and the first frame (:func:`track_id`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .. import categories
from ..config import Config, param
from .frame import ReviewFrame, dominant
from .report import ReviewEntry

#: Kinds whose ``object_id`` is a ground-truth object id (where there is ground truth).
_BY_OBJECT = ("missed", "split")
#: (source, side) of the tier-0 tracks: the model moves what ψ calls static.
MODEL_MOVES_STATIC = (("disagree_dynamic", "prediction"), ("disagree_flow", "model moves"))
NO_GT_CATEGORY = "no ground truth"


@dataclass(frozen=True)
class TrackConfig(Config):
    """How entries are linked into tracks (module docstring)."""

    link_radius_m: float = param(
        2.0,
        "without a ground-truth id: an entry continues a track when the previous frame's "
        "centroid, moved by its mean flow, lands within this distance of it (m)",
        lo=0.1,
        hi=20.0,
        step=0.1,
    )
    max_gap: int = param(
        1,
        "with a ground-truth id: frames without the failure that may lie inside one track "
        "(0: strictly consecutive frames)",
        lo=0,
        hi=10,
        step=1,
    )


@dataclass(frozen=True, eq=False)
class EntryFacts:
    """One entry and what the tracks and the overview need of its frame.

    Attributes:
        entry: the review entry.
        gt_key: "gt:ID" (or "gt:A+B" for a merge) when a ground-truth id names what the
            entry is about, else None (linked by geometry).
        category: the main ground-truth category of its points in words ("regular
            vehicle", "background"), or :data:`NO_GT_CATEGORY`.
        speed_mps: mean residual speed of its points: ground truth, else predicted.
        moved: (x, y, z) its centroid moved by its points' mean flow: where it should be
            at t+1, in frame t+1's coordinates.
        side: the entry's ``details['side']`` (which way a disagreement goes), or "".
        track_key: "track:ID", the model's own track holding most of the entry's points,
            for an entry about the prediction whose file has tracks (model/tracks.py);
            None otherwise.
    """

    entry: ReviewEntry
    gt_key: str | None
    category: str
    speed_mps: float
    moved: tuple[float, float, float]
    side: str = ""
    track_key: str | None = None

    @property
    def frame(self) -> int:
        return self.entry.frame

    @property
    def range_m(self) -> float:
        c = self.entry.centroid
        return float(math.hypot(c[0], c[1]))


def entry_facts(
    e: ReviewEntry, x: ReviewFrame, flow: np.ndarray | None, merge_min_points: int = 20
) -> EntryFacts:
    """The facts of entry ``e`` found on frame ``x``; ``flow`` (N, 3) is the flow that
    moves frame t's points to t+1 (module docstring), or None (the centroid stays)."""
    idx = e.indices
    gt_key = _gt_key(e, x, merge_min_points) if x.has_gt else None
    if x.has_gt and x.gt_category is not None and len(idx):
        c = dominant(x.gt_category[idx])
        category = "background" if c == 0 else categories.name_of(c).lower().replace("_", " ")
    else:
        category = NO_GT_CATEGORY
    speed = x.gt_speed if x.gt_speed is not None else x.pred_speed
    v = float(speed[idx].mean()) if speed is not None and len(idx) else 0.0
    shift = flow[idx].mean(axis=0) if flow is not None and len(idx) else np.zeros(3)
    mx, my, mz = (float(a + b) for a, b in zip(e.centroid, shift, strict=True))
    moved = (mx, my, mz)
    side = str(e.details.get("side", ""))
    return EntryFacts(e, gt_key, category, v, moved, side, _track_key(e, x))


def _track_key(e: ReviewEntry, x: ReviewFrame) -> str | None:
    """The model's track behind an entry about the prediction: the track holding at
    least half of its points (an entry about the labels, or on no track: None)."""
    if x.pred_track is None or e.source == "labels" or not len(e.indices):
        return None
    on = x.pred_track[e.indices]
    on = on[on > 0]
    if len(on) * 2 < len(e.indices):
        return None
    return f"track:{int(np.bincount(on).argmax())}"


def _gt_key(e: ReviewEntry, x: ReviewFrame, merge_min_points: int) -> str | None:
    if e.kind in _BY_OBJECT or (e.kind == "flow_outlier" and "speed_mps" in e.details):
        oid = e.object_id  # a moving ground-truth object
    elif e.kind == "merged":
        assert x.gt_objects is not None  # merged objects are ground-truth ones
        ids, n = np.unique(x.gt_objects[e.indices], return_counts=True)
        keep = [(k, i) for i, k in zip(ids.tolist(), n.tolist(), strict=True) if i > 0]
        keep = [i for k, i in sorted(keep, reverse=True) if k >= merge_min_points][:2]
        return "gt:" + "+".join(str(i) for i in sorted(keep)) if len(keep) == 2 else None
    else:  # false_dynamic, off-object flow outliers, A/B units: their instance
        oid = int(e.details.get("gt_instance", e.object_id))
    return f"gt:{oid}" if oid > 0 else None


@dataclass(frozen=True, eq=False)
class FailureTrack:
    """One object's failure of one kind over consecutive frames.

    Attributes:
        scene: the scene file's name (not its folder: the id survives a moved dataset).
        kind, source: as the entries'.
        key: what the track follows: "SOURCE/gt:ID", "SOURCE/track:ID" (the model's
            track) or "SOURCE/SIDE/link:ID@X,Y" (the first entry's id and rounded
            centroid).
        entries: its entries' facts, in frame order.
    """

    scene: str
    kind: str
    source: str
    key: str
    entries: tuple[EntryFacts, ...]

    @property
    def first(self) -> int:
        return self.entries[0].frame

    @property
    def last(self) -> int:
        return self.entries[-1].frame

    @property
    def frames(self) -> tuple[int, ...]:
        return tuple(sorted({f.frame for f in self.entries}))

    @property
    def points(self) -> int:
        """Affected points summed over its entries."""
        return sum(f.entry.points for f in self.entries)

    @property
    def worst(self) -> EntryFacts:
        return max(self.entries, key=lambda f: (f.entry.severity, -f.frame))

    @property
    def severity(self) -> float:
        return self.worst.entry.severity * math.log2(1 + len(self.frames))

    @property
    def tier(self) -> int:
        """0 when the model moves ψ-static points (module docstring), else 1."""
        w = self.worst
        return 0 if (self.kind, w.side) in MODEL_MOVES_STATIC else 1

    @property
    def id(self) -> str:
        return track_id(self.scene, self.kind, self.key, self.first)


def track_id(scene: str, kind: str, key: str, first: int) -> str:
    """The stable id of a track: 12 hex digits of a SHA-1 of its scene file name, kind,
    key and first frame."""
    return hashlib.sha1(f"{scene}|{kind}|{key}|{first}".encode()).hexdigest()[:12]


def build_tracks(
    scene: str, facts: Iterable[EntryFacts], cfg: TrackConfig | None = None
) -> list[FailureTrack]:
    """Group the entries of one scene into tracks (module docstring), ranked: tier 0
    first, then by severity (ties: first frame, kind, key)."""
    cfg = cfg or TrackConfig()
    by_gt: dict[tuple[str, str, str], list[EntryFacts]] = {}
    linked: dict[tuple[str, str, str], list[EntryFacts]] = {}
    for f in facts:
        e = f.entry
        key = f.gt_key if f.gt_key is not None else f.track_key  # the model's own tracks
        if key is not None:
            by_gt.setdefault((e.kind, e.source, key), []).append(f)
        else:
            linked.setdefault((e.kind, e.source, f.side), []).append(f)
    out: list[FailureTrack] = []
    for (kind, source, gt), group in by_gt.items():
        for run in _runs(sorted(group, key=lambda f: f.frame), cfg.max_gap):
            out.append(FailureTrack(scene, kind, source, f"{source}/{gt}", tuple(run)))
    for (kind, source, side), group in linked.items():
        for run in _link(group, cfg.link_radius_m):
            f0 = run[0]
            c = f0.entry.centroid
            where = f"{f0.entry.object_id}@{round(c[0])},{round(c[1])}"
            key = f"{source}/{side}/link:{where}" if side else f"{source}/link:{where}"
            out.append(FailureTrack(scene, kind, source, key, tuple(run)))
    return rank_tracks(out)


def rank_tracks(tracks: Iterable[FailureTrack]) -> list[FailureTrack]:
    return sorted(tracks, key=lambda t: (t.tier, -t.severity, t.scene, t.first, t.kind, t.key))


def _runs(group: Sequence[EntryFacts], max_gap: int) -> list[list[EntryFacts]]:
    runs: list[list[EntryFacts]] = []
    for f in group:
        if runs and f.frame - runs[-1][-1].frame <= max_gap + 1:
            runs[-1].append(f)
        else:
            runs.append([f])
    return runs


def _link(group: Sequence[EntryFacts], radius: float) -> list[list[EntryFacts]]:
    """Nearest-first matching of each frame's entries to the tracks that ended on the
    frame before (module docstring)."""
    frames: dict[int, list[EntryFacts]] = {}
    for f in group:
        frames.setdefault(f.frame, []).append(f)
    tracks: list[list[EntryFacts]] = []
    for t in sorted(frames):
        here = sorted(frames[t], key=lambda f: (-f.entry.severity, f.entry.object_id))
        open_ = [k for k, tr in enumerate(tracks) if tr[-1].frame == t - 1]
        pairs = []
        for k in open_:
            m = np.asarray(tracks[k][-1].moved)
            for j, f in enumerate(here):
                d = float(np.linalg.norm(np.asarray(f.entry.centroid) - m))
                if d <= radius:
                    pairs.append((d, k, j))
        used_k, used_j = set(), set()
        for _, k, j in sorted(pairs):
            if k not in used_k and j not in used_j:
                tracks[k].append(here[j])
                used_k.add(k)
                used_j.add(j)
        tracks += [[f] for j, f in enumerate(here) if j not in used_j]
    return tracks
