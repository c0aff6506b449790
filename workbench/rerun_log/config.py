"""What the Rerun logger draws and how much of it."""

from __future__ import annotations

from dataclasses import dataclass

from semanticflow_core.config import Config, param
from semanticflow_core.errors import InputError

#: The layer groups ``--layers`` chooses from, each a few entities of the tree.
LAYER_GROUPS = {
    "lidar": "points of t and t+1 off the ground, and the ground of t",
    "coarse": "ψ and the clusters before and after consensus",
    "icp": "the ego ICP's residuals",
    "flow": "predicted and ground-truth arrows, and the EPE",
    "confusion": "static/dynamic right or wrong, per point",
    "instances": "predicted and ground-truth moving instances",
    "slots": "the mask argmax (the paper's l̂)",
    "gru": "each GRU iteration's flow arrows",
    "gru_labels": "each GRU iteration's mask argmax",
    "losses": "a per-point heatmap of every loss term",
}
#: The default: what the Scene and Errors views start from, about 30 bytes a point; the
#: heavy diagnostic layers (losses alone are 34 bytes a point) are one flag away.
DEFAULT_LAYERS = ("lidar", "coarse", "flow", "instances", "gru")


def parse_layers(text: str) -> frozenset[str]:
    """``default``, ``all`` and group names, comma-separated, as a set of groups."""
    out: set[str] = set()
    for item in (t.strip() for t in text.split(",")):
        if item == "none":  # e.g. --layers lidar --no-... left nothing: metrics only
            continue
        if item == "default":
            out |= set(DEFAULT_LAYERS)
        elif item == "all":
            out |= set(LAYER_GROUPS)
        elif item in LAYER_GROUPS:
            out.add(item)
        else:
            raise InputError(
                "--layers", f"unknown layer group {item!r}; one of default, all, "
                f"{', '.join(LAYER_GROUPS)}"
            )  # fmt: skip
    return frozenset(out)


@dataclass(frozen=True)
class LogConfig(Config):
    """Display settings of ``semanticflow log`` (none changes what is computed)."""

    arrow_every: int = param(
        10,
        "draw every n-th flow arrow (1 = all): a full sweep of arrows is unreadable",
        lo=1,
        hi=1000,
    )
    arrow_min_m: float = param(
        0.05,
        "arrows of motion shorter than this are not drawn (m): still points would "
        "otherwise fill the view with dots",
        lo=0.0,
        hi=10.0,
        step=0.01,
    )
    arrows: str = param(
        "motion",
        "'motion': arrows show where a point goes in frame t's coordinates (ego motion "
        "removed, so only moving things have arrows); 'raw': the flow as stored "
        "(pc0 + flow in t+1's coordinates, so every point moves by the ego motion)",
        choices=("motion", "raw"),
    )
    point_radius_px: float = param(1.5, "point radius (UI points)", lo=0.1, hi=20.0, step=0.1)
    arrow_radius_m: float = param(0.06, "arrow shaft radius (m)", lo=0.0, hi=1.0, step=0.01)
    layers: str = param(
        "default",
        "the layer groups logged, comma-separated: default (lidar, coarse, flow, instances, "
        "gru), all, or group names (LAYER_GROUPS), e.g. default,losses",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        parse_layers(self.layers)  # a bad name fails before a recording is opened
