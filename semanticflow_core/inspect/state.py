"""Everything the viewers show for one frame, computed with a Trace.

:func:`frame_state` takes a pair, its coarse labels (t and t+1) and optionally a model,
and returns a :class:`FrameState`: the prediction, every loss term's value and per-point
heatmap (the self-supervised losses, on the pseudo-labels, exactly as training computes
them), the per-point EPE, the static/dynamic confusion, the per-point ``‖F − F_ego‖`` and,
without flow labels, the harm scores (:mod:`.harm_view`), and the frame's metrics. It is
pure: the Rerun logger, the Viser viewer and the review read it and never recompute.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..coarse.pipeline import FrameLabels
from ..coarse.report import QualityReport
from ..coarse.sanity import frame_sanity, frame_warnings
from ..data.frame import FramePair
from ..eval.evaluate import SegScores
from ..eval.flow import (
    REGION_PRESETS,
    EvalRegionConfig,
    bucketed_epe,
    ego_flow,
    eval_mask,
    three_way_epe,
)
from ..eval.harm import HarmConfig, HarmScores
from ..eval.motion import MotionConfig, MotionScores
from ..eval.objects import dynamic_objects
from ..eval.segmentation import binary_counts
from ..losses.config import LossConfig
from ..losses.terms import LossInputs, loss_terms, trace_terms
from ..model.infer import Prediction, predict_pair
from ..model.network import SemanticFlowNet
from ..trace import Trace
from .harm_view import ego_residual, frame_harm, frame_motion, harm_metrics, motion_metrics

# Confusion classes of static/dynamic colouring (the AnnotationContext's ids).
TN, FP, FN, TP, UNSCORED = 0, 1, 2, 3, 4
CONFUSION_NAMES = {
    TN: "static, right",
    FP: "static taken for dynamic",
    FN: "dynamic missed",
    TP: "dynamic, right",
    UNSCORED: "not scored",
}


@dataclass(frozen=True)
class LossView:
    """One loss term on one frame: its scalar and (N,) per-point values over the points
    of t (NaN where the term does not look: unseen points, or points it did not count)."""

    value: float
    per_point: np.ndarray


@dataclass(frozen=True)
class ModelSetup:
    """A loaded model and the settings it was trained with."""

    model: SemanticFlowNet
    crop_m: float
    remove_ground: bool
    loss: LossConfig = field(default_factory=LossConfig)
    device: str = "cpu"
    seed: int = 0


@dataclass(frozen=True)
class FrameState:
    """Frame t of a pair and everything computed for it.

    Attributes:
        index: the frame's index in the scene.
        pair: frames t and t+1 (``pair.ego_motion`` is the ground truth's, or None).
        labels: coarse pseudo-labels of t; ``labels1`` those of t+1 (None for the last).
        prediction: the model's output, or a predictions file's (None without either).
        losses: term -> :class:`LossView` (empty without a model).
        epe: (N,) ‖pred − gt‖ on valid points (NaN elsewhere); None without both.
        gt_dynamic: (N,) bool ground-truth dynamic mask; None without ground truth.
        gt_objects: (N,) int32 ids of the moving ground-truth objects; None without.
        confusion: (N,) uint8 predicted-vs-true dynamic class (TN/FP/FN/TP/UNSCORED) for
            the model (or ψ without one); None without ground truth.
        metrics: flat name -> value, e.g. ``loss/chamfer``, ``flow/three_way``,
            ``flow/bucket/CAR/dynamic``, ``seg/pq``, ``coarse/psi_iou``, ``harm/median``.
        trace: this frame's Trace records.
        seconds: time spent per step (``model``, ``losses``, ``metrics``).
        residual: (N,) float32 ``‖F − F_ego‖`` of the prediction against the pair's ego
            motion; None without a prediction or an ego motion (poses).
        harm: the harm scores (:mod:`.harm_view`) when the pair has a prediction and an
            ego motion but no flow labels; None otherwise.
        motion: the motion score (:mod:`.harm_view`) in the same case; None otherwise.
    """

    index: int
    pair: FramePair
    labels: FrameLabels
    labels1: FrameLabels | None
    prediction: Prediction | None
    losses: dict[str, LossView]
    epe: np.ndarray | None
    gt_dynamic: np.ndarray | None
    gt_objects: np.ndarray | None
    confusion: np.ndarray | None
    metrics: dict[str, float]
    trace: Trace
    seconds: dict[str, float]
    residual: np.ndarray | None = None
    harm: HarmScores | None = None
    motion: MotionScores | None = None

    @property
    def timestamp_ns(self) -> int:
        return self.pair.frame0.timestamp_ns

    @property
    def warnings(self) -> list[str]:
        """The labels' sanity warnings on this frame (:mod:`..coarse.sanity`)."""
        f0, f1 = self.pair.frame0, self.pair.frame1
        checked = frame_sanity(self.index, f0.points, self.labels)
        return frame_warnings(checked, (f1.timestamp_ns - f0.timestamp_ns) / 1e9)

    @property
    def has_ground_truth(self) -> bool:
        return _has_ground_truth(self.pair)


def _has_ground_truth(pair: FramePair) -> bool:
    """Flow and the true ego motion: what EPE, confusion and every metric need."""
    return pair.frame0.flow is not None and pair.ego_motion is not None


def frame_state(
    index: int,
    pair: FramePair,
    labels: FrameLabels,
    labels1: FrameLabels | None,
    model: ModelSetup | None = None,
    trace: Trace | None = None,
    region: EvalRegionConfig = REGION_PRESETS["opensceneflow"],
    min_gt_points: int = 50,
    prediction: Prediction | None = None,
) -> FrameState:
    """Run the model (when given), the losses and the metrics on one pair (module doc).
    A ``prediction`` given (read from a file, :mod:`.predictions`) is used instead of
    running a model; without the network's output it has no loss heatmaps."""
    trace = trace if trace is not None else Trace()
    ts = pair.frame0.timestamp_ns
    seconds: dict[str, float] = {}
    pred, losses = prediction, {}
    if pred is None and model is not None:
        t0 = time.perf_counter()
        # The scene's poses first, the coarse stage's ICP only without them: the ego
        # motion infer and bench give the model, so every route gives one answer.
        ego = pair.ego_motion if pair.ego_motion is not None else labels.ego_motion
        pred = predict_pair(
            model.model,
            pair,
            model.crop_m,
            model.remove_ground,
            device=model.device,
            ego_motion=ego,
            trace=trace,
        )
        seconds["model"] = time.perf_counter() - t0
        if labels1 is not None:
            t0 = time.perf_counter()
            losses = _losses(pair, labels, labels1, pred, model, trace, ts)
            seconds["losses"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    epe = gt_dyn = objects = confusion = None
    metrics = {f"loss/{k}": v.value for k, v in losses.items()}
    if _has_ground_truth(pair):
        gt_dyn = pair.dynamic_mask() & pair.frame0.valid_flow_mask()
        objects = dynamic_objects(pair)
        metrics.update(_coarse_metrics(pair, labels, min_gt_points))
        flags = labels.dufo.astype(bool)
        if pred is not None:
            epe = _epe(pair, pred.flow)
            flags = pair.dynamic_mask(pred.flow)
            metrics.update(_model_metrics(pair, pred, objects, region, min_gt_points))
        confusion = _confusion(flags, gt_dyn, pair, labels.ground)
    residual = harm = motion = None
    if pred is not None and pair.ego_motion is not None:
        residual = ego_residual(pair.frame0.points, pred.flow, pair.ego_motion)
        if pair.frame0.flow is None:  # no EPE: the harm scores say what the poses allow
            hcfg = HarmConfig(region=region)
            harm = frame_harm(pair, labels, pred, hcfg)
            metrics.update(harm_metrics(harm, hcfg))
            motion = frame_motion(pair, labels, labels1, pred, MotionConfig(region=region))
            metrics.update(motion_metrics(motion))
    seconds["metrics"] = time.perf_counter() - t0
    return FrameState(
        index, pair, labels, labels1, pred, losses, epe, gt_dyn, objects, confusion, metrics,
        trace, seconds, residual, harm, motion,
    )  # fmt: skip


def _losses(
    pair: FramePair,
    lab0: FrameLabels,
    lab1: FrameLabels,
    pred: Prediction,
    model: ModelSetup,
    trace: Trace,
    ts: int,
) -> dict[str, LossView]:
    """The training losses on the points the network saw, against the pseudo-labels."""
    seen0, seen1 = pred.seen, pred.seen1
    dev = model.device
    t = lambda a, dt=torch.float32: torch.as_tensor(a, dtype=dt, device=dev)  # noqa: E731
    f0, f1 = pair.frame0, pair.frame1
    flow_ego = ego_flow(f0.points, pred.ego_motion)
    x = LossInputs(
        t(f0.points[seen0]),
        t(f1.points[seen1]),
        t(flow_ego[seen0]),
        t(lab0.dufo[seen0], torch.bool),
        t(lab1.dufo[seen1], torch.bool),
        t(lab0.cluster[seen0], torch.long),
    )
    gen = torch.Generator().manual_seed(model.seed)
    assert pred.output is not None  # losses only for a prediction the model just made
    with torch.no_grad():
        terms = loss_terms(x, pred.output.flow, pred.output.logits, model.loss, gen)
    trace_terms(trace, terms, ts)
    out = {}
    n = f0.num_points
    for name, term in terms.items():
        full = np.full(n, np.nan, np.float32)
        vals = term.per_point.detach().cpu().numpy().astype(np.float32)
        counted = term.counted.detach().cpu().numpy().astype(bool)
        full[np.flatnonzero(seen0)[counted]] = vals[counted]
        out[name] = LossView(float(term.value.detach().item()), full)
    return out


def _epe(pair: FramePair, flow: np.ndarray) -> np.ndarray:
    f = pair.frame0
    e = np.linalg.norm(flow - f.flow, axis=1).astype(np.float32)
    e[~f.valid_flow_mask()] = np.nan
    return e


def _confusion(
    flags: np.ndarray, gt_dyn: np.ndarray, pair: FramePair, ground: np.ndarray
) -> np.ndarray:
    c = np.where(flags, np.where(gt_dyn, TP, FP), np.where(gt_dyn, FN, TN)).astype(np.uint8)
    c[~pair.frame0.valid_flow_mask() | ground.astype(bool)] = UNSCORED
    return c


def _coarse_metrics(pair: FramePair, labels: FrameLabels, min_gt_points: int) -> dict:
    rep = QualityReport()
    rep.add(pair, labels, min_gt_points)
    s = rep.summary()
    keys = ("psi_iou", "psi_precision", "psi_recall", "cluster_f1", "cluster_pq", "rand_index")
    out = {f"coarse/{k}": s[k] for k in keys}
    out["coarse/ego_trans_err_m"] = s["ego_trans_err_m"]
    out["coarse/ego_rot_err_deg"] = s["ego_rot_err_deg"]
    return out


def _model_metrics(
    pair: FramePair,
    pred: Prediction,
    objects: np.ndarray,
    region: EvalRegionConfig,
    min_gt_points: int,
) -> dict:
    f = pair.frame0
    assert f.flow is not None  # called on pairs with ground truth
    mask = eval_mask(f.points, f.ground_mask, f.valid_flow_mask(), region)
    category = f.category if f.category is not None else np.zeros(f.num_points, np.uint8)
    ego = pair.ego_flow()
    out = {}
    epe3 = three_way_epe(pred.flow, f.flow, ego, category, mask, pair.dt_s, region)
    for k in ("bs", "fs", "fd", "three_way"):
        out[f"flow/{k}"] = epe3[k]
    for cls, (static, dynamic) in bucketed_epe(
        pred.flow, f.flow, ego, category, mask, pair.dt_s
    ).items():
        out[f"flow/bucket/{cls}/static"] = static
        out[f"flow/bucket/{cls}/dynamic"] = dynamic
    gt_dyn = pair.dynamic_mask() & mask
    out["flow/dynamic_iou"] = binary_counts(pair.dynamic_mask(pred.flow)[mask], gt_dyn[mask]).iou
    seg = SegScores(min_gt_points=min_gt_points)
    seg.add(pred.instance, objects, pred.instance_score)  # as bench scores the model
    out.update({f"seg/{k}": v for k, v in seg.summary().items()})
    return out
