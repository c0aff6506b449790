"""Validation during training: the model scored on held-out scenes with ground truth.

The scores are :func:`~..bench.run.run_bench`'s for ``semanticflow``, so what model
selection sees is what ``semanticflow bench`` reports: the 3-way EPE and its parts, the
dynamic IoU, and the moving-object PQ and F1.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from .config import TrainConfig

#: The keys a validation line of ``metrics.jsonl`` carries, each prefixed ``val/``.
VAL_KEYS = ("three_way", "bs", "fs", "fd", "dynamic_iou", "pq", "f1")


def validate(
    model: torch.nn.Module, cfg: TrainConfig, scenes: list[Path], device: str = "cpu"
) -> dict[str, float]:
    """``val/<key>`` scores of ``model`` on the first ``cfg.val_pairs`` pairs (0 = all) of
    every scene in ``scenes``. The model is left in the mode it was in."""
    from ..bench.run import run_bench

    was = model.training
    model.eval()
    try:
        row = run_bench(
            scenes,
            ["semanticflow"],
            model,
            cfg,
            max_pairs=cfg.val_pairs or None,
            device=device,
        )[0].row()
    finally:
        model.train(was)
    return {f"val/{k}": float(row[k]) for k in VAL_KEYS}


def better(value: float, best: float | None) -> bool:
    """Lower is better for the selection metrics (EPEs); NaN never wins."""
    return not math.isnan(value) and (best is None or value < best)


def best_so_far(metrics: Path, key: str, upto: int) -> float | None:
    """The best ``key`` among the validation lines of ``metrics`` up to step ``upto``
    (what resume needs to go on keeping the best checkpoint)."""
    best = None
    if not metrics.exists():
        return None
    for line in metrics.read_text().splitlines():
        row = json.loads(line)
        if row.get("split") == "val" and row["step"] <= upto and key in row:
            if better(row[key], best):
                best = row[key]
    return best
