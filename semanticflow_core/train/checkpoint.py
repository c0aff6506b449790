"""Checkpoints: written atomically, and checked against the preset on load."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from .. import __version__
from ..atomic import atomic_path
from ..errors import InputError
from ..model.network import SemanticFlowNet
from .config import TrainConfig
from .config import preset as preset_config

FORMAT = "semanticflow-checkpoint"
FORMAT_VERSION = 1


def save_checkpoint(
    path: Path,
    cfg: TrainConfig,
    step: int,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer | None,
) -> None:
    state = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "version": __version__,
        "preset": cfg.preset,
        "config": cfg.to_dict(),
        "config_digest": cfg.digest(),
        "step": step,
        "model": model.state_dict(),
        "optimizer": None if optimizer is None else optimizer.state_dict(),
    }
    _save(state, path)


def load_checkpoint(path: str | Path, preset: str | None = None) -> dict[str, Any]:
    """Read and check a checkpoint; ``preset`` (when given) must match the one it holds."""
    path = Path(path)
    if preset is not None:
        preset_config(preset)  # an unknown name is refused before anything is read
    if path.is_dir():
        inside = "; best.pt is in it" if (path / "best.pt").is_file() else ""
        raise InputError(path, f"a folder, not a checkpoint file (a .pt){inside}")
    if not path.is_file():
        raise InputError(path, "no such checkpoint")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises many kinds for a bad file
        raise InputError(path, f"not a readable checkpoint ({type(e).__name__})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise InputError(path, "not a SemanticFlow checkpoint")
    if state.get("format_version") != FORMAT_VERSION:
        raise InputError(
            path,
            f"checkpoint format {state.get('format_version')} is not "
            f"{FORMAT_VERSION} (made by semanticflow {state.get('version')})",
        )
    kinds = {"preset": str, "config": dict, "model": dict, "step": int}
    for key, kind in kinds.items():
        if not isinstance(state.get(key), kind) or isinstance(state.get(key), bool):
            got = "missing" if key not in state else type(state[key]).__name__
            raise InputError(
                path, f"a damaged checkpoint: '{key}' should be {kind.__name__}, {got}"
            )
    if not all(isinstance(t, torch.Tensor) for t in state["model"].values()):
        raise InputError(path, "a damaged checkpoint: its weights are not all tensors")
    if preset is not None and state["preset"] != preset:
        raise InputError(path, f"checkpoint is from preset {state['preset']!r}, not {preset!r}")
    return state


def checkpoint_config(state: dict[str, Any], path: str | Path) -> TrainConfig:
    """The TrainConfig a loaded checkpoint holds; a damaged one is an error naming ``path``."""
    config = state["config"]
    model = config.get("model")
    if isinstance(model, dict) and "height_ref" not in model:
        # made before heights were taken from the ground: the network saw raw ego z
        config = {**config, "model": {**model, "height_ref": "ego"}}
    try:
        return TrainConfig.from_dict(config, source=str(path))
    except InputError as e:
        raise InputError(path, f"its config: {e}") from None
    except TypeError as e:
        raise InputError(path, f"its config: bad value ({e})") from None


def load_model(
    path: str | Path, device: str | torch.device = "cpu", preset: str | None = None
) -> tuple[SemanticFlowNet, TrainConfig, dict]:
    state = load_checkpoint(path, preset)
    cfg = checkpoint_config(state, path)
    model = SemanticFlowNet(cfg.model)
    try:
        model.load_state_dict(state["model"])
    except (RuntimeError, TypeError, ValueError):
        raise InputError(path, "its weights do not fit the network its config describes") from None
    return model.to(device).eval(), cfg, state


def export_checkpoint(src: str | Path, dst: str | Path) -> Path:
    """A shippable copy of a checkpoint: weights and config, no optimizer state."""
    state = load_checkpoint(src)
    state["optimizer"] = None
    dst = Path(dst)
    _save(state, dst)
    return dst


def _save(state: dict, path: Path) -> None:
    # Through a file object: given a path, torch names the zip's records after the file,
    # here the random temporary name, so the same weights never gave the same bytes.
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        torch.save(state, fh)
