"""The review of a dataset, one scene at a time: a scene's failures as ranked tracks
(:mod:`.tracks`), and :class:`TrackRow`, the plain record of one track that the
triage database (:mod:`.triage`), the overview (:mod:`.overview`) and the workbench
share.

:func:`review_scene_tracks` reads a scene as :func:`.scene.review_scene` does (labels
from the sidecar, else the coarse stage in memory; predictions checked frame by frame
before any work; A/B with ``compare_path``), and keeps, of every entry, the facts of
its frame that the tracks and the overview need (its ground-truth ids, category and
speed, and its points' flow: ground truth, else the prediction's).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from ..data.scene import Scene
from ..geometry import transform_points
from .report import ReviewConfig
from .scene import ReviewInputs, reviewed_frames
from .tracks import EntryFacts, FailureTrack, TrackConfig, build_tracks, entry_facts


@dataclass(frozen=True)
class TrackRow:
    """One track as a plain record (JSON, SQLite, CSV).

    Attributes:
        id: the stable id (:func:`.tracks.track_id`).
        scene: the scene file's name; scene_path: its path as given.
        kind, source: the entries' kind and source.
        track: the track key (what it follows: a ground-truth id or a linked chain).
        first, last: its first and last frame; frames: the frames it is on.
        points: affected points over its frames.
        severity: the track's (worst entry's × log2(1 + frames)); tier: 0 = the model
            moves ψ-static points (ranked first), else 1.
        worst_frame: the frame of its worst entry; reason: that entry's reason.
        object_id: the worst entry's id (object, cluster or predicted label).
        category: main ground-truth category of the worst entry's points, in words.
        range_m: the worst entry's distance from the sensor (m).
        speed_mps: its points' mean residual speed (ground truth, else predicted; m/s).
        labels, pred, compare: the files reviewed (None: computed / not given).
    """

    id: str
    scene: str
    scene_path: str
    kind: str
    source: str
    track: str
    first: int
    last: int
    frames: tuple[int, ...]
    points: int
    severity: float
    tier: int
    worst_frame: int
    reason: str
    object_id: int
    category: str
    range_m: float
    speed_mps: float
    labels: str | None = None
    pred: str | None = None
    compare: str | None = None

    def to_json(self) -> dict:
        d = asdict(self)
        d["frames"] = list(self.frames)
        for k in ("severity", "range_m", "speed_mps"):
            d[k] = round(float(d[k]), 4)
        return d

    @classmethod
    def from_json(cls, d: dict) -> TrackRow:
        return cls(**{**d, "frames": tuple(d["frames"])})


def track_row(
    t: FailureTrack,
    scene_path: str,
    labels: str | None,
    pred: str | None,
    compare: str | None = None,
) -> TrackRow:
    w = t.worst
    return TrackRow(
        t.id, t.scene, scene_path, t.kind, t.source, t.key, t.first, t.last, t.frames,
        t.points, t.severity, t.tier, w.frame, w.entry.reason, w.entry.object_id,
        w.category, w.range_m, w.speed_mps, labels, pred, compare,
    )  # fmt: skip


@dataclass(frozen=True)
class SceneTracks:
    """One scene's review as tracks.

    Attributes:
        scene: the scene file; labels: where its pseudo-labels came from (a file or
            'computed ...'); labels_file: that file, None when computed.
        pred, compare: the predictions files reviewed (None: not given).
        frames: frames reviewed; with_gt: how many of them have ground truth.
        tracks: ranked (tier, then severity).
    """

    scene: str
    labels: str
    labels_file: str | None
    pred: str | None
    compare: str | None
    frames: int
    with_gt: int
    tracks: tuple[FailureTrack, ...]

    def rows(self) -> list[TrackRow]:
        return [track_row(t, self.scene, self.labels_file, self.pred, self.compare)
                for t in self.tracks]  # fmt: skip


def review_scene_tracks(
    scene: Scene,
    cfg: ReviewConfig | None = None,
    track_cfg: TrackConfig | None = None,
    inputs: ReviewInputs | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SceneTracks:
    """Review ``inputs.frames`` of ``scene`` and group its failures into tracks (module
    docstring). Raises :class:`InputError` as :func:`.scene.reviewed_frames` does."""
    inputs = inputs or ReviewInputs()
    src = reviewed_frames(scene, cfg, inputs, progress)
    cfg = cfg or ReviewConfig()
    facts: list[EntryFacts] = []
    reviewed = with_gt = 0
    for r in src.frames:
        x, f0, lab = r.inputs, r.pair.frame0, r.labels
        moving = _link_flow(x.has_gt, f0, r.flow, r.ego, lab.ego_motion, r.pair.ego_motion)
        facts += [entry_facts(e, x, moving, cfg.min_points) for e in r.entries]
        reviewed += 1
        with_gt += x.has_gt
    source = src.labels
    tracks = build_tracks(scene.path.name, facts, track_cfg)
    return SceneTracks(
        str(scene.path), source, None if inputs.labels is None else str(inputs.labels.path),
        None if inputs.pred_path is None else str(inputs.pred_path),
        None if inputs.compare_path is None else str(inputs.compare_path), reviewed, with_gt,
        tuple(tracks),
    )  # fmt: skip


def _link_flow(has_gt, f0, pred_flow, *egos) -> np.ndarray | None:
    """The flow that carries frame t's points to t+1 (:mod:`.tracks`): ground truth, else
    the prediction, else the first ego motion known."""
    if has_gt:
        return np.nan_to_num(np.asarray(f0.flow, np.float64))
    if pred_flow is not None:
        return np.asarray(pred_flow, np.float64)
    em = next((m for m in egos if m is not None), None)
    return None if em is None else transform_points(em, f0.points) - f0.points
