"""One frame's harm scores (:mod:`semanticflow_core.eval.harm`) as the viewers show them.

A scene with poses and no flow labels (a KITTI sequence, a user's own logs) has no EPE,
but the poses give F_ego, the true flow of every static point, so ``‖F − F_ego‖`` says
where a prediction invents motion. :func:`frame_state` keeps two things of it:

- ``residual``: (N,) ``‖F − F_ego‖`` of every point of t, whenever there is a prediction
  and the pair's ego motion (poses or a stored ``ego_motion``), with or without flow
  labels: the viewers colour points by it;
- ``harm``: the frame's :class:`~..eval.harm.HarmScores` when the pair has no flow labels
  (with labels the EPE says more), computed exactly as ``semanticflow eval`` does for one
  pair: ψ is the frame's coarse ``dufo``, the ground the scene's mask (else the coarse
  stage's), the instances the prediction's ``instance``. :func:`harm_metrics` flattens
  it into the frame's metrics under ``harm/``;
- ``motion``: the frame's :class:`~..eval.motion.MotionScores` in the same case, computed
  as ``semanticflow eval`` does (the coarse clusters of t, ψ and the ground of t+1 from
  the labels of t+1, the prediction's instances); :func:`motion_metrics` flattens it
  under ``motion/``.
"""

from __future__ import annotations

import math

import numpy as np

from ..coarse.pipeline import FrameLabels
from ..data.frame import FramePair
from ..eval.flow import ego_flow
from ..eval.harm import HarmConfig, HarmScores, pair_harm
from ..eval.motion import MotionConfig, MotionScores, pair_motion
from ..model.infer import Prediction

#: The metric keys' prefixes (``metrics/harm/...``, ``metrics/motion/...`` in Rerun).
HARM = "harm"
MOTION = "motion"


def ego_residual(points: np.ndarray, flow: np.ndarray, ego_motion: np.ndarray) -> np.ndarray:
    """(N,) float32 ``‖F − F_ego‖`` with ``F_ego = transform(ego_motion, p) − p``."""
    d = np.asarray(flow, np.float64) - ego_flow(points, ego_motion)
    return np.linalg.norm(d, axis=1).astype(np.float32)


def frame_harm(
    pair: FramePair, labels: FrameLabels, pred: Prediction, cfg: HarmConfig
) -> HarmScores:
    """:func:`~..eval.harm.pair_harm` of ``pred`` on ``pair`` (module doc); the pair
    needs an ego motion."""
    f0 = pair.frame0
    ground = f0.ground_mask if f0.ground_mask is not None else labels.ground
    return pair_harm(f0.points, pred.flow, pair.ego_flow(), ground, labels.dufo, pred.instance, cfg)


def frame_motion(
    pair: FramePair,
    labels: FrameLabels,
    labels1: FrameLabels | None,
    pred: Prediction,
    cfg: MotionConfig,
) -> MotionScores:
    """:func:`~..eval.motion.pair_motion` of ``pred`` on ``pair`` (module doc); without
    the labels of t+1 (the last frame), no ψ of t+1 and the scene's ground mask only."""
    f0, f1 = pair.frame0, pair.frame1
    ground0 = f0.ground_mask if f0.ground_mask is not None else labels.ground
    ground1 = f1.ground_mask
    if ground1 is None and labels1 is not None:
        ground1 = labels1.ground
    psi1 = None if labels1 is None else labels1.dufo
    return pair_motion(f0.points, f1.points, pred.flow, pair.ego_flow(), ground0, ground1,
                       labels.cluster, psi1, pred.instance, cfg)  # fmt: skip


def motion_metrics(m: MotionScores) -> dict[str, float]:
    """The frame metrics of ``m``: ``motion/share_short`` (NaN without fitted objects),
    ``motion/short_points``, ``motion/objects`` and ``motion/unverified_points``."""
    return {
        f"{MOTION}/share_short": float(m.share_short),
        f"{MOTION}/short_points": float(m.short),
        f"{MOTION}/objects": float(len(m.objects)),
        f"{MOTION}/unverified_points": float(m.unverified),
    }


def band_key(kind: str, lo: float, hi: float) -> str:
    """A band as a metric name: ``range_0-10m``, ``range_35m_up``, ``height_below_0.5m``
    (characters an entity path takes unescaped)."""
    if math.isinf(lo):
        return f"{kind}_below_{hi:g}m"
    if math.isinf(hi):
        return f"{kind}_{lo:g}m_up"
    return f"{kind}_{lo:g}-{hi:g}m"


def harm_metrics(h: HarmScores, cfg: HarmConfig) -> dict[str, float]:
    """The frame metrics of ``h`` (NaN where a figure has no points):

    - ``harm/median``, ``harm/p90``: median and ``high_percentile`` of ``‖F − F_ego‖`` (m);
    - ``harm/share/above_<t>``: share of the points with ``‖F − F_ego‖ > t`` m, for each
      of ``deviation_thresholds_m``;
    - ``harm/share/static_moved_<h>``: share of the points ψ calls static moved more than
      ``harm_threshold_m``; ``harm/band/range_<band>``, ``harm/band/height_<band>`` the
      same per range and height band (with ψ only);
    - ``harm/static_instances``: predicted moving instances lying mostly on ψ-static
      points (with ψ and predicted instances only).
    """
    out = {f"{HARM}/median": h.median_m, f"{HARM}/p{cfg.high_percentile:g}": h.high_m}
    for t in h.thresholds_m:
        out[f"{HARM}/share/above_{t:g}"] = h.share_above(t)
    if h.static is not None:
        out[f"{HARM}/share/static_moved_{cfg.harm_threshold_m:g}"] = h.static.share
        for kind, bands in (("range", h.range_bands), ("height", h.height_bands)):
            for b in bands or ():  # both come with the static share (ψ given)
                out[f"{HARM}/band/{band_key(kind, b.lo_m, b.hi_m)}"] = b.share
    if h.instances is not None:
        out[f"{HARM}/static_instances"] = float(len(h.instances))
    return {k: float(v) for k, v in out.items()}
