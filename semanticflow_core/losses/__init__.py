"""Self-supervised losses: SeFlow's four terms and SemanticFlow's four, each a pure
function returning its scalar and per-point values.

The names are imported on first use, so reading :mod:`.config` (the weights and the
presets) does not import torch.
"""

import importlib

_WHERE = {
    "LossTerm": ".common",
    "reduce": ".common",
    "PRESETS": ".config",
    "TERMS": ".config",
    "LossConfig": ".config",
    "LossInputs": ".terms",
    "loss_terms": ".terms",
    "total": ".terms",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_WHERE[name], __name__), name)
