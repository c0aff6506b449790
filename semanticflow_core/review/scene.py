"""The label-failure review over a scene: pseudo-labels, predictions and ground truth in,
a ranked :class:`~.review.ReviewReport` out.

Frames t that have a successor are reviewed. Their pseudo-labels come from a sidecar
(:func:`~semanticflow_core.coarse.labels_file.open_labels`) or, without one, from the
coarse stage run in memory over the frames plus ``context`` frames each side (the whole
scene: the same labels ``semanticflow label`` writes). Predictions come from a file of
``semanticflow infer`` (read with :func:`.evaluate.read_prediction`); every wanted frame
is checked in it before any work, so a predictions file of another scene fails at once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..coarse.config import CoarseConfig
from ..coarse.labels_file import LabelsFile
from ..coarse.pipeline import FrameLabels
from ..coarse.window import label_frames
from ..data.frame import FramePair
from ..data.scene import Scene
from ..errors import InputError
from ..eval.evaluate import open_predictions, read_prediction, read_tracks
from .compare import compare_frame
from .frame import ReviewFrame, review_inputs
from .kinds import review_frame
from .report import ReviewConfig, ReviewEntry, ReviewReport, rank

NEEDS_GT_OR_PRED = "no ground truth and no predictions: review needs ground truth or --pred"


def frame_has_ground_truth(scene: Scene, i: int) -> bool:
    """Whether pair ``i`` has ground-truth flow and an ego motion (stored or from poses),
    from the file's keys only."""
    if not scene.has_key(i, "flow"):
        return False
    return scene.has_key(i, "ego_motion") or (
        scene.has_key(i, "pose") and scene.has_key(i + 1, "pose")
    )


@dataclass(frozen=True)
class ReviewedFrame:
    """One reviewed frame: what the detectors saw, its pair and labels, the model's flow
    and ego motion (None without predictions), and its entries (not yet ranked)."""

    inputs: ReviewFrame
    pair: FramePair
    labels: FrameLabels
    flow: np.ndarray | None
    ego: np.ndarray | None
    entries: list[ReviewEntry]


@dataclass(frozen=True)
class ReviewSource:
    """Where a review's labels came from (a file, or computed), and its frame stream."""

    labels: str
    frames: Iterator[ReviewedFrame]


@dataclass(frozen=True)
class ReviewInputs:
    """What a review reads besides the scene: the labels (None: computed in memory with
    ``coarse`` over ``context`` frames around the wanted ones), model A's predictions and
    model B's (an A/B review: where B is worse than A, better with ``improved``), and the
    frames (None: all)."""

    labels: LabelsFile | None = None
    pred_path: str | Path | None = None
    compare_path: str | Path | None = None
    frames: range | None = None
    coarse: CoarseConfig | None = None
    context: int = 3
    improved: bool = False


def reviewed_frames(
    scene: Scene,
    cfg: ReviewConfig | None = None,
    inputs: ReviewInputs | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ReviewSource:
    """Review ``inputs.frames`` of ``scene`` one at a time (module doc). With
    ``inputs.compare_path`` the entries are the A/B review's of :mod:`.compare`.

    Every input is checked here, before the first frame: raises :class:`InputError` when
    no wanted frame has a successor, when there is neither ground truth nor
    ``pred_path``, or when a file does not fit the scene.
    """
    inputs = inputs or ReviewInputs()
    labels, pred_path, compare_path = inputs.labels, inputs.pred_path, inputs.compare_path
    frames, coarse, context, improved = (
        inputs.frames, inputs.coarse, inputs.context, inputs.improved
    )  # fmt: skip
    if compare_path is not None and pred_path is None:
        raise InputError("--compare", "needs --pred: A's predictions, to compare B's with")
    n = len(scene)
    wanted = [i for i in (frames if frames is not None else range(n)) if i + 1 < n]
    if not wanted:
        raise InputError(scene.path, "no frame with a successor (a pair) to review")
    if pred_path is None and not any(frame_has_ground_truth(scene, i) for i in wanted):
        raise InputError(scene.path, NEEDS_GT_OR_PRED)
    cfg = cfg or ReviewConfig()
    coarse = coarse or CoarseConfig()
    pred = open_predictions(Path(pred_path), scene, wanted) if pred_path is not None else None
    try:
        pred_b = open_predictions(Path(compare_path), scene, wanted) if compare_path else None
    except BaseException:
        if pred is not None:
            pred.close()
        raise
    stream: Iterator[tuple[int, FrameLabels]]
    if labels is not None:
        stream = ((i, labels.frame(i, scene.num_points(i))) for i in wanted)
        source = str(labels.path)
    else:
        stream = label_frames(scene, wanted[0], wanted[-1] + 1, coarse, context, None, progress)
        source = f"computed in memory (CoarseConfig {coarse.digest()}, context {context})"

    def run() -> Iterator[ReviewedFrame]:
        wanted_set = set(wanted)
        try:
            for done, (i, lab) in enumerate(stream, start=1):
                if i not in wanted_set:
                    continue
                pair = scene.pair(i)
                f0 = pair.frame0
                flow = label = ego = track = None
                if pred is not None:
                    flow, label, _ = read_prediction(
                        pred, f0.timestamp_ns, f0.num_points, pred_path, i
                    )
                    g = pred[str(f0.timestamp_ns)]
                    ego = np.asarray(g["ego_motion"][()], np.float64) if "ego_motion" in g else None
                    track = read_tracks(pred, f0.timestamp_ns, f0.num_points, pred_path, i)
                x = review_inputs(i, pair, lab, flow, label, ego, track)
                if pred_b is None:
                    entries = review_frame(x, cfg)
                else:
                    n_pts = f0.num_points
                    flow_b, _, _ = read_prediction(pred_b, f0.timestamp_ns, n_pts, compare_path, i)
                    gt = f0.flow if x.has_gt else None
                    assert flow is not None  # B comes with A's predictions
                    entries = compare_frame(x, flow, flow_b, gt, cfg, improved)
                yield ReviewedFrame(x, pair, lab, flow, ego, entries)
                if progress and labels is not None:
                    progress(done, len(wanted))
        finally:
            for f in (pred, pred_b):
                if f is not None:
                    f.close()

    return ReviewSource(source, run())


def review_scene(
    scene: Scene,
    cfg: ReviewConfig | None = None,
    inputs: ReviewInputs | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ReviewReport:
    """Review ``inputs.frames`` of ``scene`` and rank the failures (module doc; the
    errors are :func:`reviewed_frames`')."""
    cfg, inputs = cfg or ReviewConfig(), inputs or ReviewInputs()
    src = reviewed_frames(scene, cfg, inputs, progress)
    entries: list[ReviewEntry] = []
    reviewed: list[tuple[int, int, bool]] = []
    for r in src.frames:
        entries += r.entries
        reviewed.append((r.inputs.index, r.inputs.timestamp_ns, r.inputs.has_gt))
    return rank(
        entries, reviewed, str(scene.path), src.labels,
        None if inputs.pred_path is None else str(inputs.pred_path), cfg,
        None if inputs.compare_path is None else str(inputs.compare_path),
    )  # fmt: skip
