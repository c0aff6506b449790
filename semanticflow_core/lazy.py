"""Lazy re-exports for a package whose modules import torch.

A package lists which submodule holds each public name; the name is imported on first
use, so reading a torch-free submodule (config, presets) never pulls torch in.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(package: str, where: dict[str, str]) -> tuple[list[str], Callable[[str], Any]]:
    """``__all__`` and a module ``__getattr__`` for ``package``: ``where`` maps each name
    to the relative module (e.g. ``".config"``) that defines it."""

    def __getattr__(name: str) -> Any:  # Any: the type checker sees the names as such
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(where[name], package), name)

    return sorted(where), __getattr__
