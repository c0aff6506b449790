"""The crop of a training or inference pair (:class:`PairDatasetConfig`): a square range
and ground removal. Free of torch, so configs that hold it load quickly."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config, param
from .frame import FramePair


@dataclass(frozen=True)
class PairDatasetConfig(Config):
    """How pairs are cropped before they reach a model."""

    range_m: float = param(
        0.0,
        "keep points with |x| and |y| below this (a square, as "
        "OpenSceneFlow crops); 0 keeps every point",
        lo=0.0,
        hi=1000.0,
    )
    remove_ground: bool = param(False, "drop points flagged by the ground mask")


def crop_pair(pair: FramePair, cfg: PairDatasetConfig) -> FramePair:
    """Apply the range crop and ground removal to both frames of ``pair``."""
    frames = []
    for f in (pair.frame0, pair.frame1):
        keep = np.ones(f.num_points, dtype=bool)
        if cfg.range_m > 0:
            keep &= (np.abs(f.points[:, 0]) < cfg.range_m) & (np.abs(f.points[:, 1]) < cfg.range_m)
        if cfg.remove_ground and f.ground_mask is not None:
            keep &= ~f.ground_mask
        frames.append(f if keep.all() else f.select(keep))
    return FramePair(frames[0], frames[1], pair.ego_motion)
