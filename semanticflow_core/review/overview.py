"""Where the labels or the model fail, over a whole dataset: the tracks counted by kind ×
range band × speed band × category.

A track is counted once, in the bands of its worst entry: its distance from the sensor
(:data:`RANGE_BANDS`: 0–15, 15–30, 30+ m) and its points' mean residual speed
(:data:`SPEED_BANDS`: static under 0.5 m/s, the dynamic threshold; walking pace under
2 m/s; 2–8 m/s; 8+ m/s: ground truth, else predicted), and under the main ground-truth
category of its points ("no ground truth" without). The cells also sum the tracks'
affected points. Pure: the figure is drawn by the workbench.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from ..data.frame import DYNAMIC_SPEED_MPS
from .dataset import TrackRow

#: (label, lower bound in m), increasing.
RANGE_BANDS = (("0–15 m", 0.0), ("15–30 m", 15.0), ("30+ m", 30.0))
#: (label, lower bound in m/s), increasing.
SPEED_BANDS = (
    ("static", 0.0),
    (f"{DYNAMIC_SPEED_MPS:g}–2 m/s", DYNAMIC_SPEED_MPS),
    ("2–8 m/s", 2.0),
    ("8+ m/s", 8.0),
)


def band(value: float, bands: tuple[tuple[str, float], ...]) -> str:
    """The label of the last band whose lower bound ``value`` reaches (the first below)."""
    out = bands[0][0]
    for label, lo in bands:
        if value >= lo:
            out = label
    return out


@dataclass(frozen=True)
class Cell:
    """One cell of the overview: its four coordinates, the tracks and their points."""

    kind: str
    range_band: str
    speed_band: str
    category: str
    tracks: int
    points: int


def overview(rows: Iterable[TrackRow]) -> list[Cell]:
    """The non-empty cells, most tracks first (ties: kind, category, then the bands in
    their order)."""
    counts: dict[tuple[str, str, str, str], list[int]] = {}
    for r in rows:
        key = (r.kind, band(r.range_m, RANGE_BANDS), band(r.speed_mps, SPEED_BANDS), r.category)
        c = counts.setdefault(key, [0, 0])
        c[0] += 1
        c[1] += r.points
    order_r = {b: k for k, (b, _) in enumerate(RANGE_BANDS)}
    order_s = {b: k for k, (b, _) in enumerate(SPEED_BANDS)}
    cells = [Cell(*k, *v) for k, v in counts.items()]
    return sorted(
        cells,
        key=lambda c: (-c.tracks, c.kind, c.category, order_r[c.range_band], order_s[c.speed_band]),
    )


def totals(cells: Iterable[Cell], axis: str) -> dict[str, int]:
    """Tracks per value of one coordinate (``kind``, ``range_band``, ``speed_band`` or
    ``category``)."""
    out: dict[str, int] = {}
    for c in cells:
        v = getattr(c, axis)
        out[v] = out.get(v, 0) + c.tracks
    return out


def format_overview(cells: list[Cell], top: int = 20) -> str:
    """The overview as Markdown: the cells (most tracks first), then the totals per
    range and speed band."""
    if not cells:
        return "overview: no tracks"
    lines = [
        "| kind | category | range | speed | tracks | points |",
        "|---|---|---|---|---:|---:|",
    ]
    for c in cells[:top]:
        lines.append(
            f"| {c.kind.replace('_', ' ')} | {c.category} | {c.range_band} | {c.speed_band} "
            f"| {c.tracks} | {c.points} |"
        )
    if len(cells) > top:
        lines.append(f"| … {len(cells) - top} more cells | | | | | |")
    by_range = totals(cells, "range_band")
    by_speed = totals(cells, "speed_band")
    lines += [
        "",
        "by range: " + ", ".join(f"{b} {by_range.get(b, 0)}" for b, _ in RANGE_BANDS),
        "by speed: " + ", ".join(f"{b} {by_speed.get(b, 0)}" for b, _ in SPEED_BANDS),
    ]
    return "\n".join(lines)
