"""A torch Dataset of consecutive frame pairs over a folder of scene files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch.utils.data

from ..config import Config, param
from ..errors import InputError
from .frame import FramePair
from .scene import Scene, scene_files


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


class PairDataset(torch.utils.data.Dataset):
    """Every consecutive pair of every scene in ``root`` (a folder of ``*.h5`` or a list
    of files). Items are :class:`FramePair`; scenes are opened lazily per worker.

    Use ``collate_fn=collate_pairs`` in a DataLoader: pairs have different point counts.
    """

    def __init__(self, root: str | Path | list[str | Path], cfg: PairDatasetConfig | None = None):
        self.cfg = cfg or PairDatasetConfig()
        if isinstance(root, str | Path):
            root = Path(root)
            paths = scene_files(root)
        else:
            paths = [Path(p) for p in root]
        self.scenes = [Scene(p) for p in paths]
        self.index: list[tuple[int, int]] = [
            (s, i) for s, scene in enumerate(self.scenes) for i in range(scene.num_pairs)
        ]
        if not self.index:
            raise InputError(
                paths[0] if len(paths) == 1 else root,
                "no frame pairs: every scene has a single frame",
            )

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, k: int) -> FramePair:
        s, i = self.index[k]
        return crop_pair(self.scenes[s].pair(i), self.cfg)


def collate_pairs(batch: list[FramePair]) -> list[FramePair]:
    """Keep a batch as a list: pairs differ in size, and the model packs them itself."""
    return list(batch)
