"""Plotly figures of the tuning app (pure: data in, figure out; no Streamlit)."""

from __future__ import annotations

import math

import numpy as np

from workbench import palette

from .compute import METRICS, PSI_DYNAMIC, PSI_GROUND, PSI_STATIC, TopDown

_PSI_COLOURS = {
    PSI_STATIC: palette.BACKGROUND,
    PSI_DYNAMIC: palette.DYNAMIC,
    PSI_GROUND: palette.GROUND,
}
# Drawn in this order, so the rare error classes land on top of the static mass.
_ORDER = (4, 12, 0, 10, 3, 11, 1, 2)
#: Points the top-down map draws at most (a browser draws more only slowly).
MAX_POINTS = 25_000


def balanced_sample(classes: np.ndarray, budget: int = MAX_POINTS, seed: int = 0) -> np.ndarray:
    """Sorted indices of at most ``budget`` points, spread over the classes: each class
    keeps up to a floor (half the budget shared evenly), the rest of the budget goes in
    proportion to what each class has left. So every class present is drawn, however
    many points one other class has (a frame of 100k ψ-dynamic points still shows its
    ground); a small class (an error class, usually) is drawn whole. The same points on
    every call (``seed``)."""
    classes = np.asarray(classes)
    if len(classes) <= budget:
        return np.arange(len(classes))
    kinds, counts = np.unique(classes, return_counts=True)
    floor = max(budget // (2 * len(kinds)), 1)
    take = np.minimum(counts, floor)
    left, room = counts - take, budget - int(take.sum())
    if room > 0 and left.sum() > 0:
        take += np.floor(room * left / left.sum()).astype(take.dtype)
    rng = np.random.default_rng(seed)
    keep = [
        rng.choice(np.flatnonzero(classes == k), int(n), replace=False)
        for k, n in zip(kinds, take, strict=True)
    ]
    return np.sort(np.concatenate(keep))


def _rgb(c: tuple[int, int, int]) -> str:
    return f"rgb({c[0]},{c[1]},{c[2]})"


def _plotly():
    try:
        import plotly.graph_objects as go
    except ImportError:
        raise ImportError("plotly is not installed: pip install -e '.[viewers]'") from None
    return go


def topdown_figure(view: TopDown, extent_m: float = 50.0, max_points: int = MAX_POINTS):
    """Bird's-eye scatter of a frame, one trace per class (so the legend toggles them),
    of at most ``max_points`` points spread over the classes (:func:`balanced_sample`)."""
    go = _plotly()
    fig = go.Figure()
    colours = {**palette.CONFUSION_COLOURS, **_PSI_COLOURS}
    keep = balanced_sample(view.classes, max_points)
    xy, classes = view.xy[keep], view.classes[keep]
    for k in sorted(view.names, key=lambda k: _ORDER.index(k) if k in _ORDER else 99):
        sel = classes == k
        if not view.counts.get(k) or not sel.any():
            continue
        fig.add_trace(
            go.Scattergl(
                x=xy[sel, 0],
                y=xy[sel, 1],
                mode="markers",
                name=f"{view.names[k]} ({view.counts[k]:,})",
                marker={"size": 2 if k in (0, 4, 10, 12) else 3, "color": _rgb(colours[k])},
                hoverinfo="skip",
            )
        )
    fig.update_layout(
        height=600,
        margin={"l": 10, "r": 10, "t": 30, "b": 10},
        plot_bgcolor="rgb(20,20,24)",
        showlegend=True,  # also for a frame of one class (Plotly hides a lone trace's)
        # Below the map: above it the toolbar would cover it, beside it squeezes the map.
        legend={"itemsizing": "constant", "orientation": "h", "y": -0.05, "yanchor": "top"},
        xaxis={"range": [-extent_m, extent_m], "showgrid": False},
        yaxis={
            "range": [-extent_m, extent_m],
            "scaleanchor": "x",
            "showgrid": False,
        },
    )
    return fig


def sweep_figure(name: str, points: list[tuple], metrics: list[str], current=None):
    """Metrics against a threshold's values. ``points``: (value, summary or None, error)."""
    go = _plotly()
    fig = go.Figure()
    for m in metrics:
        xs, ys = [], []
        for value, summary, _ in points:
            v = summary.get(m) if summary else None
            xs.append(value)
            ys.append(None if v is None or (isinstance(v, float) and math.isnan(v)) else v)
        fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines+markers", name=METRICS[m][0]))
    bad = [v for v, s, err in points if err is not None]
    if bad:
        fig.add_trace(
            go.Scatter(
                x=bad,
                y=[0.0] * len(bad),
                mode="markers",
                name="invalid config",
                marker={"symbol": "x", "size": 10, "color": _rgb(palette.DYNAMIC)},
            )
        )
    if current is not None:
        fig.add_vline(x=current, line_dash="dash", line_color="grey")
    fig.update_layout(
        title={"text": f"quality against {name}", "y": 0.99, "yanchor": "top"},
        height=470,
        margin={"l": 10, "r": 10, "t": 70, "b": 10},
        legend={"orientation": "h", "y": 1.01, "yanchor": "bottom"},
        xaxis={"title": name},
        yaxis={"title": "metric"},
    )
    return fig
