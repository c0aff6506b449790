"""Clicking a point: the nearest point to the clicked ray, and what is known about it."""

from __future__ import annotations

import numpy as np

from semanticflow_core.categories import name_of
from semanticflow_core.inspect.state import CONFUSION_NAMES, FrameState

from ..frame_geometry import display_motion
from .layers import ground_mask


def nearest_to_ray(
    points: np.ndarray,
    origin: np.ndarray,
    direction: np.ndarray,
    radius_m: float = 0.1,
    max_angle_rad: float = 0.02,
) -> int | None:
    """Index of the point a click on the ray ``origin + s · direction`` (s > 0) meant.

    The front-most point within ``radius_m`` of the ray wins (what the eye sees first);
    when none is that close, the point at the smallest angle from the ray, if below
    ``max_angle_rad``. None when nothing is near the ray or every point is behind.
    """
    if len(points) == 0:
        return None
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    v = np.asarray(points, np.float64) - np.asarray(origin, np.float64)
    s = v @ d
    perp = np.linalg.norm(v - s[:, None] * d, axis=1)
    front = s > 0
    hits = front & (perp <= radius_m)
    if hits.any():
        idx = np.flatnonzero(hits)
        return int(idx[np.argmin(s[idx])])
    if not front.any():
        return None
    angle = np.where(front, np.arctan2(perp, np.maximum(s, 1e-12)), np.inf)
    best = int(np.argmin(angle))
    return best if angle[best] <= max_angle_rad else None


def point_values(
    state: FrameState, i: int, tracks: dict[int, dict] | None = None
) -> dict[str, object]:
    """Everything known about point ``i`` of frame t, as name -> value (vectors as
    3-tuples of floats; absent things are left out). ``tracks``: the prediction file's
    track summaries by id, for the point's track's frames and speed."""
    f0, lab = state.pair.frame0, state.labels
    p = f0.points[i].astype(np.float64)
    out: dict[str, object] = {
        "point": int(i),
        "xyz": _vec(p),
        "range_m": float(np.linalg.norm(p - f0.sensor_origin)),
        "ground": bool(ground_mask(state)[i]),
        "psi": int(lab.dufo[i]),
        "cluster_raw": int(lab.cluster_raw[i]),
        "cluster": int(lab.cluster[i]),
    }
    ego, _ = display_motion(state)
    ego_flow = p @ ego[:3, :3].T + ego[:3, 3] - p
    if state.prediction is not None:
        flow = state.prediction.flow[i].astype(np.float64)
        out["pred_flow"] = _vec(flow)
        out["pred_residual_m"] = float(np.linalg.norm(flow - ego_flow))
        out["pred_label"] = int(state.prediction.label[i])
        out["pred_score"] = float(state.prediction.score[i])
        out["pred_instance"] = int(state.prediction.instance[i])
        out["seen"] = bool(state.prediction.seen[i])
        if state.prediction.track is not None:
            k = int(state.prediction.track[i])
            out["pred_track"] = k
            t = (tracks or {}).get(k)
            if t is not None:  # the whole track, from the prediction file
                frames = t["frames"]
                out["track_frames"] = f"{frames[0]}–{frames[-1]} ({len(frames)} frames)"
                out["track_speed_mps"] = float(t["mean_speed_mps"])
    if state.has_ground_truth and f0.flow is not None and state.gt_dynamic is not None:
        out["gt_valid"] = bool(f0.valid_flow_mask()[i])
        out["gt_flow"] = _vec(f0.flow[i].astype(np.float64))
        out["gt_residual_m"] = float(np.linalg.norm(f0.flow[i] - ego_flow))
        out["gt_dynamic"] = bool(state.gt_dynamic[i])
        if f0.instance_id is not None:
            out["gt_instance"] = int(f0.instance_id[i])
        if f0.category is not None:
            out["gt_category"] = name_of(int(f0.category[i]))
        if state.gt_objects is not None:
            out["gt_moving_object"] = int(state.gt_objects[i])
        if state.confusion is not None:
            out["confusion"] = CONFUSION_NAMES[int(state.confusion[i])]
    if state.epe is not None:
        out["epe_m"] = float(state.epe[i])
    for name, view in state.losses.items():
        out[f"loss/{name}"] = float(view.per_point[i])
    return out


def values_markdown(values: dict[str, object]) -> str:
    """A two-column markdown table of :func:`point_values`."""
    rows = ["| | |", "|---|---|"]
    for k, v in values.items():
        rows.append(f"| {k} | {_fmt(v)} |")
    return "\n".join(rows)


def _vec(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _fmt(v: object) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"
    if isinstance(v, float):
        return "n/a (not counted)" if np.isnan(v) else f"{v:.4g}"
    return str(v)
