"""Scoring flow predictions of a scene against its ground truth (3-way EPE)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..data.frame import FramePair
from ..data.scene import Scene
from .flow import REGION_PRESETS, EvalRegionConfig, FlowScores, eval_mask, three_way_epe


def score_pair(
    pair: FramePair, pred_flow: np.ndarray, cfg: EvalRegionConfig = REGION_PRESETS["opensceneflow"]
) -> dict[str, float]:
    """3-way EPE of ``pred_flow`` on one pair with ground truth (region of ``cfg``)."""
    f = pair.frame0
    if f.flow is None:
        raise ValueError("score_pair: the pair has no ground-truth flow")
    mask = eval_mask(f.points, f.ground_mask, f.valid_flow_mask(), cfg)
    category = f.category if f.category is not None else np.zeros(f.num_points, np.uint8)
    return three_way_epe(pred_flow, f.flow, pair.ego_flow(), category, mask, pair.dt_s, cfg)


def score_scene(
    scene: Scene,
    predict: Callable[[FramePair], np.ndarray],
    cfg: EvalRegionConfig = REGION_PRESETS["opensceneflow"],
) -> FlowScores:
    """Accumulate the 3-way EPE of ``predict(pair)`` over the pairs that have ground truth."""
    scores = FlowScores()
    for pair in scene.pairs():
        if pair.frame0.flow is not None and pair.ego_motion is not None:
            scores.add(score_pair(pair, predict(pair), cfg))
    return scores


def ego_only(pair: FramePair) -> np.ndarray:
    """The ego-motion-only baseline: every point moves with F_ego (zero residual)."""
    return pair.ego_flow()
