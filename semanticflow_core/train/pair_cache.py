"""The pair cache: what a training step needs that depends only on the fixed points.

A pair's cropped points, its pseudo-labels (or ground truth), SeFlow's cluster-flow
targets and L_SMC's neighbour graph never change during a run, yet building them takes
about 70 ms a pair (the KD-tree searches, the HDF5 reads), more than a tenth of a step.
:func:`prepare_pairs` builds each once, before training, into one ``.npz`` per pair under
``RUN_DIR/pairs-<digest>/``, beside the run's labels; the training dataset then only
reads them. The digest covers everything the cached values depend on (the crop, the loss
parameters that shape targets and graphs, not the terms' weights, the coarse config,
supervised or not, the teacher, and each scene's fingerprint), so a changed config or
scene never reads a stale entry, and a run that only reweighs the terms reuses the cache.
Files are written atomically, and a run resumed after an interruption reuses every
finished entry.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from ..atomic import atomic_path
from ..coarse.labels_file import scene_fingerprint
from ..data.scene import file_sha256
from ..losses.config import LossConfig
from ..losses.neighbourhoods import SmcGraph
from .config import TrainConfig
from .workers import loader_options

#: LossConfig fields only the training step reads: a run that changes them alone reuses
#: another's cache. Every other field is in the key, so a field added later is too
#: until it is listed here; ``cluster`` and ``smc`` count only as on or off.
STEP_ONLY_LOSS_FIELDS = frozenset(
    {
        "chamfer", "dynamic_chamfer", "static", "bf", "rigid", "dom", "truncate_m",
        "focal_alpha", "focal_gamma", "focal_beta", "dom_delta_m", "dom_points",
        "rigid_on_instances", "rigid_link_m", "rigid_max_flow_diff_m", "cluster_balance",
        "slow_cluster_weight",
    }
)  # fmt: skip


def cached_loss_fields(loss: LossConfig) -> dict:
    """The part of a LossConfig the cached values depend on (the cache key's ``loss``)."""
    out = {k: v for k, v in loss.to_dict().items() if k not in STEP_ONLY_LOSS_FIELDS}
    out["cluster"], out["smc"] = loss.cluster > 0, loss.smc > 0
    return out


def cache_folder(run_dir: Path, cfg: TrainConfig, scenes) -> Path:
    """``RUN_DIR/pairs-<digest>`` for this config and these (open) scenes."""
    key = {
        # 2: samples carry ground_z; 3: teacher flow, slow movers; 4: walkers; 5: the
        # teacher route cuts instances t+1 shows still (split_still) and refits the pieces
        "format": 5,
        "data": cfg.data.to_dict(),
        "loss": cached_loss_fields(cfg.loss),
        "coarse": cfg.coarse.to_dict(),
        "supervised": cfg.supervised,
        "teacher": [file_sha256(cfg.teacher), cfg.teacher_moving_m] if cfg.teacher else "",
        "scenes": [[s.path.name, scene_fingerprint(s)] for s in scenes],
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    return Path(run_dir) / f"pairs-{digest}"


def entry_path(folder: Path, scene_name: str, i: int) -> Path:
    return folder / f"{Path(scene_name).stem}_{i:05d}.npz"


def save_sample(path: Path, sample) -> None:
    """One :class:`~.data.TrainSample` as an uncompressed ``.npz`` (atomically)."""
    arrays = {}
    for f in fields(sample):
        value = getattr(sample, f.name)
        if isinstance(value, SmcGraph):
            arrays["smc_cols"], arrays["smc_weights"] = value.cols, value.weights
        elif value is not None:
            arrays[f.name] = value
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **cast(dict[str, Any], arrays))


def load_sample(path: Path, cls):
    """The sample :func:`save_sample` wrote, as ``cls`` (a TrainSample)."""
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    smc = None
    if "smc_cols" in arrays:
        smc = SmcGraph(arrays.pop("smc_cols"), arrays.pop("smc_weights"))
    return cls(**arrays, smc=smc)


def prepare_pairs(
    dataset,
    folder: Path,
    workers: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Build every missing entry of ``dataset`` (a TrainingPairs) into ``folder``, with
    ``workers`` DataLoader processes; returns how many were built."""
    folder.mkdir(parents=True, exist_ok=True)
    todo = [k for k in range(len(dataset)) if not dataset.cached_path(k, folder).is_file()]
    loader = torch.utils.data.DataLoader(
        _Uncached(dataset, todo),
        batch_size=None,
        num_workers=workers,
        collate_fn=_as_is,
        **loader_options(workers),
    )
    for n, (k, sample) in enumerate(loader, start=1):
        save_sample(dataset.cached_path(k, folder), sample)
        if progress:
            progress(n, len(todo))
    return len(todo)


def _as_is(item):
    return item  # keep numpy arrays as they are (the default collate makes tensors)


class _Uncached(torch.utils.data.Dataset):
    """The listed items of a TrainingPairs, computed from the scene, with their index."""

    def __init__(self, dataset, todo: list[int]):
        self.dataset, self.todo = dataset, todo

    def __len__(self) -> int:
        return len(self.todo)

    def __getitem__(self, j: int):
        k = self.todo[j]
        return k, self.dataset.compute(k)
