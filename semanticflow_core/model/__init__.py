"""SemanticFlow's network in pure PyTorch (CPU or GPU, no compiled extensions).

The names are imported on first use, so reading :mod:`.config` does not import torch.
"""

import importlib

_WHERE = {
    "MODEL_PRESETS": ".config",
    "ModelConfig": ".config",
    "ModelBatch": ".network",
    "ModelOutput": ".network",
    "SemanticFlowNet": ".network",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_WHERE[name], __name__), name)
