"""Model selection after training: every checkpoint a run saved, scored on a validation
set, the best one picked.

Training keeps ``best.pt`` by the validation it was given; a handful of validation scenes
makes that choice noisy (docs/model.md). This scores the saved ``ckpt_*.pt`` of one or
more runs on another (larger) validation set with the same scores as training's
validation (:func:`.validate.validate`, i.e. ``bench``), so a choice can be remade
without retraining, and across runs.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError

_STEP = re.compile(r"ckpt_(\d+)\.pt$")


@dataclass(frozen=True)
class Scored:
    """One checkpoint's validation scores (``val/<key>``, as in ``metrics.jsonl``)."""

    path: Path
    step: int
    scores: dict[str, float]


@dataclass(frozen=True)
class Selection:
    """Every candidate in the order given, and the best by ``key`` (lower is better)."""

    candidates: list[Scored]
    best: Scored
    key: str


def candidates(sources: list[Path]) -> list[Path]:
    """The checkpoints ``sources`` name: a run folder gives its periodic ``ckpt_*.pt`` in
    step order (``best.pt`` and ``last.pt`` repeat one of them); a file is itself."""
    out: list[Path] = []
    for src in sources:
        if src.is_dir():
            found = sorted(src.glob("ckpt_*.pt"), key=_step_of)
            if not found:
                raise InputError(src, "a folder without periodic checkpoints (ckpt_*.pt)")
            out += found
        elif src.is_file():
            out.append(src)
        else:
            raise InputError(src, "no such checkpoint or run folder")
    return out


def select_checkpoint(
    paths: list[Path],
    scenes: list[Path],
    key: str = "three_way",
    pairs: int = 3,
    device: str = "cpu",
    progress: Callable[[int, int], None] | None = None,
) -> Selection:
    """Score each checkpoint of ``paths`` on the first ``pairs`` pairs (0 = all) of every
    scene in ``scenes``; the lowest ``val/<key>`` wins (the first one on a tie, NaN never)."""
    from ..config import field_choices
    from .checkpoint import load_model
    from .config import TrainConfig
    from .validate import better, validate

    keys = field_choices(TrainConfig, "select_by")  # the lower-is-better scores
    if key not in keys:
        raise InputError("--key", f"unknown {key!r}; one of {', '.join(keys)}")
    if not paths:
        raise InputError("select", "no checkpoints to score")
    loaded = [load_model(p, device) for p in paths]  # every file read before any scoring
    scored: list[Scored] = []
    best: Scored | None = None
    for i, (path, (model, cfg, state)) in enumerate(zip(paths, loaded, strict=True)):
        scores = validate(model, dataclasses.replace(cfg, val_pairs=pairs), scenes, device)
        s = Scored(path, int(state["step"]), scores)
        scored.append(s)
        if better(scores[f"val/{key}"], None if best is None else best.scores[f"val/{key}"]):
            best = s
        if progress is not None:
            progress(i + 1, len(paths))
    if best is None:
        raise InputError("select", f"every checkpoint scored NaN on val/{key}")
    return Selection(scored, best, key)


def _step_of(path: Path) -> int:
    """The step in a periodic checkpoint's name (``ckpt_000200.pt`` -> 200; -1 if none)."""
    m = _STEP.search(path.name)
    return int(m[1]) if m else -1
