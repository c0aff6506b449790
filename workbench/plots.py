"""Static pictures (matplotlib): a top-down view of a frame with its ground-truth flow."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from semanticflow_core import categories as cat
from semanticflow_core.atomic import atomic_path
from semanticflow_core.data.frame import Frame, FramePair

from .palette import instance_colour

# Category colours for the picture; the rest get a hue of their own (category_colour).
_COLOURS = {
    "REGULAR_VEHICLE": "#1f77b4",
    "PEDESTRIAN": "#d62728",
    "BICYCLIST": "#ff7f0e",
    "BICYCLE": "#ff7f0e",
    "BOX_TRUCK": "#17becf",
    "BUS": "#9467bd",
    "TRUCK": "#17becf",
}


def category_colour(index: int) -> str:
    """A colour of its own for a category the table above does not list."""
    r, g, b = instance_colour(index)
    return f"#{r:02x}{g:02x}{b:02x}"


def topdown_png(
    source: FramePair | Frame,
    out: str | Path,
    extent_m: float = 50.0,
    title: str = "",
    arrows_per_object: int = 4,
) -> Path:
    """Bird's-eye view of frame t: ground light grey, structures dark grey, foreground by
    category, and arrows of the residual (non-ego) ground-truth flow scaled to 1 s. A
    lone :class:`Frame` (a scene's last sweep, which has no t+1) is drawn without arrows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pair = source if isinstance(source, FramePair) else None
    f = source.frame0 if isinstance(source, FramePair) else source
    p = f.points
    inside = (np.abs(p[:, 0]) < extent_m) & (np.abs(p[:, 1]) < extent_m)
    ground = f.ground_mask if f.ground_mask is not None else np.zeros(f.num_points, bool)
    category = f.category if f.category is not None else np.zeros(f.num_points, np.uint8)

    fig, ax = plt.subplots(figsize=(9, 9), dpi=110)
    ax.set_facecolor("white")
    sel = inside & ground
    ax.scatter(p[sel, 0], p[sel, 1], s=0.3, c="#d0d0d0", linewidths=0, label="ground")
    sel = inside & ~ground & (category == 0)
    ax.scatter(p[sel, 0], p[sel, 1], s=0.6, c="#555555", linewidths=0, label="background")
    for c in np.unique(category[inside & (category > 0)]):
        name = cat.name_of(int(c))
        sel = inside & (category == c)
        ax.scatter(
            p[sel, 0],
            p[sel, 1],
            s=1.5,
            c=_COLOURS.get(name) or category_colour(int(c)),
            linewidths=0,
            label=name.lower().replace("_", " "),
        )
    if pair is not None and f.flow is not None and pair.ego_motion is not None:
        residual = f.flow - pair.ego_flow()
        dyn = inside & pair.dynamic_mask()
        idx = _spread(dyn, f.instance_id, arrows_per_object)
        scale = 1.0 / max(pair.dt_s, 1e-6)  # metres per second: one second of motion
        ax.quiver(
            p[idx, 0],
            p[idx, 1],
            residual[idx, 0] * scale,
            residual[idx, 1] * scale,
            angles="xy",
            scale_units="xy",
            scale=1.0,
            width=0.0025,
            headwidth=4,
            color="black",
            label="residual flow (1 s)",
        )
    _top_down_axes(ax, extent_m, ego_label="ego")
    ax.set_title(title or f"frame {f.timestamp_ns}: {f.num_points} points")
    _legend(ax)
    return _save(fig, out)


def _top_down_axes(ax, extent_m: float, ego_label: str | None = None) -> None:
    """The ego marker, a square view of ``extent_m`` either way, and the axis labels."""
    ax.scatter([0], [0], marker="^", c="magenta", s=60, label=ego_label)
    ax.set_xlim(-extent_m, extent_m)
    ax.set_ylim(-extent_m, extent_m)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")


def _legend(ax) -> None:
    legend = ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    for handle in legend.legend_handles:  # equal, readable legend markers
        if hasattr(handle, "set_sizes"):
            handle.set_sizes([30])


def _save(fig, out: str | Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out


def _spread(mask: np.ndarray, instance: np.ndarray | None, k: int) -> np.ndarray:
    """Indices of up to ``k`` points per instance among ``mask``, spread over each one."""
    idx = np.flatnonzero(mask)
    if instance is None or len(idx) == 0:
        return idx[:: max(len(idx) // 50, 1)]
    out = []
    for i in np.unique(instance[idx]):
        members = idx[instance[idx] == i]
        out.append(members[np.linspace(0, len(members) - 1, min(k, len(members))).astype(int)])
    return np.concatenate(out)


def error_png(
    pair: FramePair,
    pred_flow: np.ndarray,
    out: str | Path,
    extent_m: float = 40.0,
    title: str = "",
    dynamic_mps: float = 0.5,
) -> Path:
    """Where a predicted flow is wrong, top-down, two panels over the non-ground points:
    the per-point end-point error (0–1 m), and the dynamic confusion (predicted and true
    motion beyond ``dynamic_mps`` · dt) with the true (green) and predicted (red)
    residual arrows of the moving objects, scaled to 1 s."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = pair.frame0
    p = f.points
    ground = f.ground_mask if f.ground_mask is not None else np.zeros(f.num_points, bool)
    sel = ~ground & (np.abs(p[:, 0]) < extent_m) & (np.abs(p[:, 1]) < extent_m)
    ego = pair.ego_flow()
    epe = np.linalg.norm(pred_flow - f.flow, axis=1)
    thr = dynamic_mps * pair.dt_s
    true_dyn = np.linalg.norm(f.flow - ego, axis=1) >= thr
    pred_dyn = np.linalg.norm(pred_flow - ego, axis=1) >= thr
    fig, axes = plt.subplots(1, 2, figsize=(16, 8), dpi=100)
    order = np.argsort(epe[sel])  # large errors drawn last, on top
    idx = np.flatnonzero(sel)[order]
    sc = axes[0].scatter(p[idx, 0], p[idx, 1], c=epe[idx], s=0.8, cmap="magma_r", vmin=0, vmax=1)
    fig.colorbar(sc, ax=axes[0], fraction=0.04, label="EPE (m)")
    axes[0].set_title(f"end-point error, mean {epe[sel].mean():.3f} m over non-ground points")
    kinds = (
        ("static, right", ~true_dyn & ~pred_dyn, "#c8c8c8", 0.4),
        ("moving, found", true_dyn & pred_dyn, "#2ca02c", 1.2),
        ("moving, missed", true_dyn & ~pred_dyn, "#1f77b4", 1.6),
        ("static, moved (false dynamic)", ~true_dyn & pred_dyn, "#d62728", 1.6),
    )
    for name, m, colour, size in kinds:
        k = sel & m
        axes[1].scatter(
            p[k, 0], p[k, 1], s=size, c=colour, linewidths=0, label=f"{name}: {int(k.sum())}"
        )
    arrows = _spread(sel & true_dyn, f.instance_id, 3)
    scale = 1.0 / max(pair.dt_s, 1e-6)
    for flow, colour, name in ((f.flow, "green", "true"), (pred_flow, "red", "predicted")):
        r = (flow - ego)[arrows] * scale
        axes[1].quiver(
            p[arrows, 0],
            p[arrows, 1],
            r[:, 0],
            r[:, 1],
            angles="xy",
            scale_units="xy",
            scale=1.0,
            width=0.002,
            color=colour,
            label=f"{name} residual (1 s)",
        )
    axes[1].set_title("dynamic confusion and motion")
    for ax in axes:
        _top_down_axes(ax, extent_m)
    _legend(axes[1])
    fig.suptitle(title or f"frame {f.timestamp_ns}")
    return _save(fig, out)


def instances_png(
    pair: FramePair,
    label: np.ndarray,
    instance: np.ndarray,
    out: str | Path,
    extent_m: float = 40.0,
    title: str = "",
) -> Path:
    """Moving-object segmentation, top-down, three panels over the non-ground points: the
    true moving objects, the mask head's argmax l̂ (the paper's instances) and the
    instances of :mod:`semanticflow_core.model.instances` (what ``bench`` scores); each id
    in its own colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from semanticflow_core.eval.objects import dynamic_objects

    f = pair.frame0
    p = f.points
    ground = f.ground_mask if f.ground_mask is not None else np.zeros(f.num_points, bool)
    sel = ~ground & (np.abs(p[:, 0]) < extent_m) & (np.abs(p[:, 1]) < extent_m)
    panels = [
        ("mask argmax l̂ (slots > 0)", label),
        ("instances (p_fg > 0.5, grouped by distance and flow)", instance),
    ]
    if f.flow is not None and pair.ego_motion is not None:
        panels.insert(0, ("true moving objects", dynamic_objects(pair)))
    fig, axes = plt.subplots(1, len(panels), figsize=(8 * len(panels), 8), dpi=90)
    cmap = plt.get_cmap("tab20")
    for ax, (name, ids) in zip(np.atleast_1d(axes), panels, strict=True):
        off = sel & (ids <= 0)
        ax.scatter(p[off, 0], p[off, 1], s=0.4, c="#c8c8c8", linewidths=0, label="none")
        on = sel & (ids > 0)
        ax.scatter(p[on, 0], p[on, 1], s=1.6, c=cmap(ids[on] % 20), linewidths=0)
        ax.set_title(f"{name}: {len(np.unique(ids[on]))} ids, {int(on.sum())} points")
        _top_down_axes(ax, extent_m)
    first = np.atleast_1d(axes)[0]
    first.set_title(f"{title or f'frame {f.timestamp_ns}'}\n{first.get_title()}")
    return _save(fig, out)
