"""Evaluating a predictions file against a scene's ground truth: both metric families.

Flow (over the evaluation region, ground excluded by default): 3-way EPE (frame means
averaged over frames, and pooled), AV2 2024 bucketed normalised EPE, dynamic IoU
(predicted residual ≥ 0.5 m/s·dt against the ground truth's), strict/relaxed accuracy,
outliers and angle error (point-weighted over all frames).

Segmentation (over the same points): the predicted moving instances (``instance`` where
the file has it, as ``infer`` writes, else ``label``, whose slot 0 is the static
background) against the *moving* ground-truth objects (:func:`~.objects.dynamic_objects`):
AP (segment score = mean ``instance_score``, else ``label_score``, of its points, 1.0
when the file has neither), PQ,
F1, precision and recall pooled at IoU ≥ 0.5, mIoU (Hungarian, per frame, averaged) and
the Rand index over the points in a predicted segment or a moving object (averaged).
Objects under ``min_gt_points`` points are ignored.

Harm (:mod:`.harm`, when asked for): every pair with an ego motion (poses or a stored
``ego_motion``), with flow labels or without, gets the deviation of the prediction from
F_ego, and with the coarse ψ that the caller reads from a label sidecar, the harm on
static points and the instances invented on them. A scene with poses and no flow labels
gets only these, which is what a user's own logs usually allow.

Motion (:mod:`.motion`, when asked for): on the same pairs, each object the coarse stage
(its clusters, from the caller) or the model (its moving instances) calls dynamic is
registered rigidly onto t+1, and the points the prediction leaves short of that fit are
counted: what flow labels would show as FD, without them.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from ..data import checks
from ..data.frame import FramePair
from ..data.scene import Scene, frame_name, made_from
from ..data.validity import valid_rows
from ..errors import InputError, require_file
from .flow import (
    REGION_PRESETS,
    BucketTable,
    EvalRegionConfig,
    FlowScores,
    accuracy,
    bucket_table,
    eval_mask,
    three_way_epe,
)
from .harm import HarmConfig, HarmScores, pair_harm, pool_harm
from .motion import MotionConfig, MotionScores, pair_motion, pool_motion
from .objects import dynamic_objects
from .segmentation import (
    EMPTY,
    BinaryCounts,
    InstanceMatch,
    average_precision,
    binary_counts,
    match_instances,
    mean_iou,
    rand_index,
)
from .tracking import TrackingScores, tracking_scores


@dataclass
class SegScores:
    """Segmentation metrics accumulated over frames (see the module docstring)."""

    min_gt_points: int = 50
    match: InstanceMatch = EMPTY
    ap_frames: list = field(default_factory=list)
    miou: list[float] = field(default_factory=list)
    ri: list[float] = field(default_factory=list)

    def add(self, pred: np.ndarray, objects: np.ndarray, point_score: np.ndarray | None = None):
        """One frame: predicted ids and ground-truth ids over the same points."""
        self.match = self.match + match_instances(pred, objects, min_gt_points=self.min_gt_points)
        ids = np.unique(pred[pred > 0])
        score = np.ones(len(pred)) if point_score is None else point_score
        self.ap_frames.append(
            (pred, {int(i): float(score[pred == i].mean()) for i in ids}, objects)
        )
        self.miou.append(mean_iou(pred, objects, self.min_gt_points))
        union = (pred > 0) | (objects > 0)
        if union.sum() >= 2:
            self.ri.append(rand_index(pred[union], objects[union]))

    def summary(self) -> dict[str, float]:
        mean = lambda v: float(np.nanmean(v)) if len(v) else float("nan")  # noqa: E731
        ap = (
            average_precision(self.ap_frames, min_gt_points=self.min_gt_points)
            if self.ap_frames
            else float("nan")
        )
        return {
            "ap": ap,
            "pq": self.match.pq,
            "f1": self.match.f1,
            "precision": self.match.precision,
            "recall": self.match.recall,
            "miou": mean(self.miou),
            "ri": mean(self.ri),
        }


@dataclass
class EvalReport:
    flow: FlowScores = field(default_factory=FlowScores)
    buckets: BucketTable | None = None
    dynamic: BinaryCounts = field(default_factory=BinaryCounts)
    accuracy_sums: dict[str, float] = field(default_factory=dict)
    points: int = 0
    seg: SegScores = field(default_factory=SegScores)
    harm: list[HarmScores] = field(default_factory=list)  # one per pair with ego motion
    harm_pairs: list[int] = field(default_factory=list)  # the pair index of each of those
    harm_cfg: HarmConfig | None = None  # None: harm not asked for
    motion: list[MotionScores] = field(default_factory=list)  # on the harm pairs
    motion_cfg: MotionConfig | None = None  # None: the motion score not asked for
    # per pair with flow labels and the file's ``track``: the moving objects' ids and the
    # predicted track ids over the scored points (:mod:`.tracking`)
    track_gt: list[np.ndarray] = field(default_factory=list)
    track_pred: list[np.ndarray] = field(default_factory=list)

    def tracking(self) -> TrackingScores | None:
        """S_assoc, S_cls, LSTQ and id switches of the file's tracks; None without them."""
        return tracking_scores(self.track_gt, self.track_pred) if self.track_pred else None

    def harm_pooled(self) -> HarmScores | None:
        """The harm of every pair pooled (:func:`~.harm.pool_harm`); None when not run."""
        if self.harm_cfg is None or not self.harm:
            return None
        return pool_harm(self.harm, self.harm_cfg, self.harm_pairs)

    def motion_pooled(self) -> MotionScores | None:
        """The motion score of every pair pooled (:func:`~.motion.pool_motion`); None
        when not run."""
        if self.motion_cfg is None or not self.motion:
            return None
        return pool_motion(self.motion, self.motion_cfg, self.harm_pairs)

    def summary(self) -> dict:
        """The flow and segmentation metrics (``frames`` 0 and no metrics when no pair has
        flow labels), and ``harm`` (pooled and per pair) when it was run."""
        out: dict = {"frames": self.flow.frames}
        if self.flow.frames:
            out = self._gt_summary()
        pooled = self.harm_pooled()
        if pooled is not None:
            out["harm"] = {
                "pooled": pooled.to_dict(),
                "pairs": [
                    {"pair": i, **h.to_dict()}
                    for i, h in zip(self.harm_pairs, self.harm, strict=True)
                ],
            }
        motion = self.motion_pooled()
        if motion is not None:
            out["motion"] = {
                "pooled": motion.to_dict(),
                "pairs": [
                    {"pair": i, **{k: v for k, v in m.to_dict().items() if k != "worst"}}
                    for i, m in zip(self.harm_pairs, self.motion, strict=True)
                ],
            }
        return out

    def _gt_summary(self) -> dict:
        f = self.flow.summary()
        buckets = self.buckets.scores() if self.buckets is not None else {}
        acc = {k: v / max(self.points, 1) for k, v in self.accuracy_sums.items()}
        out = {
            "frames": f["frames"],
            "flow": {
                **{k: f[k] for k in ("bs", "fs", "fd", "three_way")},
                **{f"pooled_{k}": f[f"pooled_{k}"] for k in ("bs", "fs", "fd", "three_way")},
                "dynamic_iou": self.dynamic.iou,
                **acc,
                "bucketed": {k: {"static": s, "dynamic": d} for k, (s, d) in buckets.items()},
            },
            "seg": self.seg.summary(),
        }
        tracks = self.tracking()
        if tracks is not None:
            out["tracking"] = tracks.to_json()
        return _clean(out)


def _clean(x):
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    return None if isinstance(x, float) and math.isnan(x) else x


def read_prediction(
    f: h5py.File, ts: int, n: int, path: str | Path | None, index: int | None = None
) -> tuple[np.ndarray, ...]:
    """Flow, segment ids and scores of the scene frame ``index`` (timestamp ``ts``, ``n``
    points) from an open predictions file."""
    key = str(ts)
    name = frame_name(index, ts)
    if key not in f:
        raise InputError(path, f"no prediction for {name}")
    g = f[key]
    if not isinstance(g, h5py.Group):
        raise InputError(path, f"{name}: '{key}' is not a group of predictions")
    seg, conf = ("instance", "instance_score") if "instance" in g else ("label", "label_score")
    where = f"{path} [{name}]"
    for k in ("flow", seg):
        if k not in g:
            raise InputError(path, f"{name} lacks '{k}'")
    flow = checks.as_dtype(where, "flow", g["flow"], np.float32)
    label = checks.as_dtype(where, seg, g[seg], np.int64)
    # A frame that lost invalid points (--drop-invalid) holds a row per file point and
    # marks the rows of the n points the scene frame kept.
    valid = valid_rows(where, g, len(label)) if label.ndim == 1 else None
    rows = n if valid is None else len(label)
    kept = rows if valid is None else int(valid.sum())
    if flow.shape != (rows, 3) or label.shape != (rows,) or kept != n:
        count = kept if valid is not None else len(flow) if flow.ndim else 0
        raise InputError(
            path,
            f"{name}: prediction for {count} points, the scene "
            f"frame has {n} (predictions of another scene?)",
        )
    if not np.isfinite(flow).all():
        raise InputError(path, f"{name}: {int((~np.isfinite(flow)).any(axis=1).sum())} "
                         "predicted flows are NaN or Inf")  # fmt: skip
    score = checks.as_dtype(where, conf, g[conf], np.float64) if conf in g else np.ones(rows)
    if score.shape != (rows,):
        raise InputError(path, f"{name}: {conf} has shape {score.shape}, not ({rows},)")
    if not np.isfinite(score).all():
        raise InputError(path, f"{name}: {conf} has NaN or Inf values")
    if valid is not None:
        flow, label, score = flow[valid], label[valid], score[valid]
    return flow, label, score


def read_tracks(
    f: h5py.File, ts: int, n: int, path: str | Path | None, index: int | None = None
) -> np.ndarray | None:
    """(n,) int64 track ids of the scene frame ``index`` (``infer`` writes ``track``), or
    None when the file has none (files older than the tracks)."""
    g = f[str(ts)]
    if "track" not in g:
        return None
    where = f"{path} [{frame_name(index, ts)}]"
    track = checks.as_dtype(where, "track", g["track"], np.int64)
    valid = valid_rows(where, g, len(track)) if track.ndim == 1 else None
    if valid is not None:
        track = track[valid]
    if track.shape != (n,):
        raise InputError(
            path, f"{frame_name(index, ts)}: track has shape {track.shape}, not ({n},)"
        )
    return track


def open_predictions(path: Path, scene: Scene, wanted: list[int]) -> h5py.File:
    """The predictions file, checked to hold every wanted frame with the scene's points."""
    require_file(path)
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise InputError(path, f"not a readable HDF5 file ({str(e)[:100]})") from None
    try:
        warn_if_stale(path, f.attrs, scene)
        for i in wanted:
            ts = scene.timestamps[i]
            g = f.get(str(ts))
            if not isinstance(g, h5py.Group) or "flow" not in g or "label" not in g:
                raise InputError(path, f"no prediction (flow and label) for {frame_name(i, ts)}")
            if g["label"].shape != (scene.file_points(i),):  # one row per point of the file
                raise InputError(
                    path,
                    f"{frame_name(i, ts)}: prediction for {g['label'].shape[0]} points, the scene "
                    f"frame has {scene.file_points(i)} (predictions of another scene?)",
                )
    except BaseException:
        f.close()
        raise
    return f


def warn_if_stale(path: Path, attrs, scene: Scene) -> None:
    """One warning when the prediction file at ``path`` was made from another version of
    ``scene`` (its recorded marks, :func:`~..data.scene.made_from`; files older than the
    marks pass silently), as stale labels are flagged."""
    if made_from(attrs, scene) is False:
        warnings.warn(
            f"{path}: stale: {scene.path.name} changed since these predictions were made "
            f"(run `semanticflow infer {scene.path}` again)",
            stacklevel=3,
        )


#: ``(pair index, pair) -> (ψ, ground)`` of frame t for the harm scores, each None when
#: unknown: what a label sidecar says (``dufo``, ``ground``). The caller reads it, since
#: ``eval/`` imports no coarse stage. A scene's own ground mask is used before this one.
HarmInputs = Callable[[int, FramePair], tuple[np.ndarray | None, np.ndarray | None]]

#: ``(pair index, pair) -> (clusters of t, ψ of t+1, ground of t+1)`` for the motion
#: score, each None when unknown: what a label sidecar says (``cluster``, ``dufo``,
#: ``ground``). A scene's own ground mask of t+1 is used before this one.
MotionInputs = Callable[
    [int, FramePair], tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]
]


def evaluate(
    pred_path: Path,
    scene: Scene,
    region: EvalRegionConfig = REGION_PRESETS["opensceneflow"],
    min_gt_points: int = 50,
    harm: HarmConfig | None = None,
    harm_inputs: HarmInputs | None = None,
    motion: MotionConfig | None = None,
    motion_inputs: MotionInputs | None = None,
) -> EvalReport:
    """Score every pair of ``scene`` that has ground truth and a prediction; with ``harm``,
    also the harm (:mod:`.harm`) of every pair with an ego motion, ground truth or not,
    with ψ and ground from ``harm_inputs``, and with ``motion`` (which needs ``harm``)
    the motion score (:mod:`.motion`) of the same pairs, with the clusters, ψ of t+1 and
    ground of t+1 from ``motion_inputs``. Predicted instances are the file's
    ``instance``, else its ``label`` (as for the segmentation scores)."""
    pred_path = Path(pred_path)
    require_file(pred_path)
    if motion is not None and harm is None:
        raise ValueError("evaluate: the motion score is computed on the harm pairs: give harm")
    rep = EvalReport(seg=SegScores(min_gt_points), harm_cfg=harm, motion_cfg=motion)
    try:
        f = h5py.File(pred_path, "r")
    except OSError as e:
        raise InputError(pred_path, f"not a readable HDF5 file ({str(e)[:100]})") from None
    flow_no_ego = False  # flow labels on a pair without an ego motion
    with f:
        warn_if_stale(pred_path, f.attrs, scene)
        for i, pair in enumerate(scene.pairs()):
            f0 = pair.frame0
            flow_no_ego = flow_no_ego or (f0.flow is not None and pair.ego_motion is None)
            if pair.ego_motion is None or (f0.flow is None and harm is None):
                continue
            flow, label, score = read_prediction(f, f0.timestamp_ns, f0.num_points, pred_path, i)
            ego = pair.ego_flow()
            if harm is not None:
                psi, ground = harm_inputs(i, pair) if harm_inputs else (None, None)
                if f0.ground_mask is not None:
                    ground = f0.ground_mask
                rep.harm.append(pair_harm(f0.points, flow, ego, ground, psi, label, harm))
                rep.harm_pairs.append(i)
                if motion is not None:
                    f1 = pair.frame1
                    cluster, psi1, ground1 = (
                        motion_inputs(i, pair) if motion_inputs else (None, None, None)
                    )
                    if f1.ground_mask is not None:
                        ground1 = f1.ground_mask
                    rep.motion.append(pair_motion(
                        f0.points, f1.points, flow, ego, ground, ground1, cluster, psi1, label,
                        motion,
                    ))  # fmt: skip
            if f0.flow is None:
                continue
            m = eval_mask(f0.points, f0.ground_mask, f0.valid_flow_mask(), region)
            cat = f0.category if f0.category is not None else np.zeros(f0.num_points, np.uint8)
            rep.flow.add(three_way_epe(flow, f0.flow, ego, cat, m, pair.dt_s, region))
            table = bucket_table(flow, f0.flow, ego, cat, m, pair.dt_s)
            rep.buckets = table if rep.buckets is None else rep.buckets + table
            thr = region.dynamic_speed_mps * pair.dt_s
            rep.dynamic = rep.dynamic + binary_counts(
                (np.linalg.norm(flow - ego, axis=1) >= thr)[m],
                (np.linalg.norm(f0.flow - ego, axis=1) >= thr)[m],
            )
            n = int(m.sum())
            if n:
                for k, v in accuracy(flow, f0.flow, m).items():
                    rep.accuracy_sums[k] = rep.accuracy_sums.get(k, 0.0) + v * n
                rep.points += n
            objects = dynamic_objects(pair)[m]  # for the instances and their tracks
            rep.seg.add(label[m], objects, score[m])
            track = read_tracks(f, f0.timestamp_ns, f0.num_points, pred_path, i)
            if track is not None:  # older files have none
                rep.track_gt.append(objects)
                rep.track_pred.append(track[m])
    if rep.flow.frames == 0 and not rep.harm:
        if harm is None:
            raise InputError(scene.path, "no pair with ground truth to evaluate")
        what = "flow ground truth but" if flow_no_ego else "neither flow ground truth nor"
        raise InputError(
            scene.path,
            f"{what} poses (or a stored ego_motion): nothing to score the predictions against",
        )
    return rep
