"""Self-supervised losses: SeFlow's four terms and SemanticFlow's four, each a pure
function returning its scalar and per-point values.

The names are imported on first use, so reading :mod:`.config` (the weights and the
presets) does not import torch.
"""

from ..lazy import lazy_exports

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

__all__, __getattr__ = lazy_exports(__name__, _WHERE)
