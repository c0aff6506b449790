"""SemanticFlow's network in pure PyTorch (CPU or GPU, no compiled extensions).

The names are imported on first use, so reading :mod:`.config` does not import torch.
"""

from ..lazy import lazy_exports

_WHERE = {
    "MODEL_PRESETS": ".config",
    "ModelConfig": ".config",
    "ModelBatch": ".network",
    "ModelOutput": ".network",
    "SemanticFlowNet": ".network",
}

__all__, __getattr__ = lazy_exports(__name__, _WHERE)
