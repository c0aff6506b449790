"""A torch Dataset of consecutive frame pairs over a folder of scene files."""

from __future__ import annotations

from pathlib import Path

import torch.utils.data

from ..errors import InputError
from .crop import PairDatasetConfig, crop_pair
from .frame import FramePair
from .scene import Scene, scene_files


class PairDataset(torch.utils.data.Dataset):
    """Every consecutive pair of every scene in ``root`` (a folder of ``*.h5`` or a list
    of files). Items are :class:`FramePair`; scenes are opened lazily per worker.

    Use ``collate_fn=collate_pairs`` in a DataLoader: pairs have different point counts.
    """

    def __init__(self, root: str | Path | list[str | Path], cfg: PairDatasetConfig | None = None):
        self.cfg = cfg or PairDatasetConfig()
        source: str | Path
        if isinstance(root, str | Path):
            source = Path(root)
            paths = scene_files(source)
        else:
            paths = [Path(p) for p in root]
            source = f"{len(paths)} scenes"
        self.scenes = [Scene(p) for p in paths]
        self.index: list[tuple[int, int]] = [
            (s, i) for s, scene in enumerate(self.scenes) for i in range(scene.num_pairs)
        ]
        if not self.index:
            raise InputError(
                paths[0] if len(paths) == 1 else source,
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
