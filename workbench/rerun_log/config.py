"""What the Rerun logger draws and how much of it."""

from __future__ import annotations

from dataclasses import dataclass

from semanticflow_core.config import Config, param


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
    gru: bool = param(True, "log each GRU iteration's flow and labels (timeline gru_iter)")
    losses: bool = param(True, "log a per-point heatmap for every loss term")
