"""What the viewer draws for one frame, as plain arrays (pure; no viser here).

Everything is placed by the rule both viewers share (:mod:`workbench.frame_geometry`):
frame t's ego coordinates, t+1 moved there by the frame's display motion, a flow arrow
from p to ``inv(ego) · (p + flow)``, the EPE on one colour scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from semanticflow_core.data.frame import DYNAMIC_SPEED_MPS
from semanticflow_core.eval.harm import HarmConfig
from semanticflow_core.inspect.compare import EPE_DELTA, FLOW_DIFF
from semanticflow_core.inspect.state import FrameState

from .. import palette
from ..frame_geometry import display_motion, motion_vectors, pc1_in_t

#: The point layers and the arrow layers, in the order the GUI lists them.
CLOUD_LAYERS = ("pc0", "pc1", "ground", "psi", "clusters", "error")
ARROW_LAYERS = ("flow_pred", "flow_gt")
LAYER_TITLES = {
    "pc0": "points of t",
    "pc1": "points of t+1",
    "ground": "ground",
    "psi": "ψ (coarse dynamic)",
    "clusters": "clusters",
    "error": "error (EPE)",
    "flow_pred": "predicted flow",
    "flow_gt": "ground-truth flow",
}
#: Layers that need ground truth, a model, or both.
NEEDS_GT = {"flow_gt", "error"}
NEEDS_MODEL = {"flow_pred", "error"}

LOSS_PREFIX = "loss: "
#: The colour-by choice of ‖F − F_ego‖ (``FrameState.residual``): a prediction and poses.
RESIDUAL = "|F − F_ego|"


@dataclass(frozen=True)
class Cloud:
    points: np.ndarray  # (N, 3) float32
    colours: np.ndarray  # (N, 3) uint8


@dataclass(frozen=True)
class Arrows:
    segments: np.ndarray  # (M, 2, 3) float32: start, end
    colours: np.ndarray  # (M, 3) uint8
    total: int  # arrows before subsampling


@dataclass(frozen=True)
class Layers:
    clouds: dict[str, Cloud]
    arrows: dict[str, Arrows]
    notes: list[str] = field(default_factory=list)


def colour_options(state: FrameState) -> list[str]:
    """The colour-by choices this frame supports (ground truth and model ones only when
    present; every loss term the model's losses return)."""
    out = ["instance", "raw clusters", "ψ", "ground", "frame"]
    if state.has_ground_truth:
        out += ["GT instance", "GT dynamic", "confusion"]
    if state.prediction is not None:
        out += ["predicted label", "predicted instance"]
        if state.prediction.track is not None:  # a prediction file with tracks (--pred)
            out.append("predicted track")
        if state.epe is not None:
            out.append("EPE")
        if state.residual is not None:
            out.append(RESIDUAL)
    out += [LOSS_PREFIX + k for k in state.losses]
    return out


def colours(state: FrameState, by: str) -> np.ndarray:
    """(N, 3) uint8 colours of the points of t for colour-by choice ``by``."""
    lab, f0 = state.labels, state.pair.frame0
    n = f0.num_points
    flag = lambda m, c: np.where(np.asarray(m, bool)[:, None], c, palette.BACKGROUND)  # noqa: E731
    if by == "instance":
        return palette.instance_colours(lab.cluster)
    if by == "raw clusters":
        return palette.instance_colours(lab.cluster_raw)
    if by == "ψ":
        return flag(lab.dufo, palette.DYNAMIC).astype(np.uint8)
    if by == "ground":
        return flag(ground_mask(state), palette.GROUND).astype(np.uint8)
    if by == "frame":
        return np.tile(np.array(palette.FRAME0, np.uint8), (n, 1))
    if by == "GT instance" and state.gt_objects is not None:
        return palette.instance_colours(state.gt_objects)
    if by == "GT dynamic" and state.gt_dynamic is not None:
        return flag(state.gt_dynamic, palette.DYNAMIC).astype(np.uint8)
    if by == "confusion" and state.confusion is not None:
        return palette.confusion_colours(state.confusion)
    if by == "predicted label" and state.prediction is not None:
        return palette.instance_colours(state.prediction.label)
    if by == "predicted instance" and state.prediction is not None:
        return palette.instance_colours(state.prediction.instance)
    if by == "predicted track" and state.prediction is not None:
        if state.prediction.track is not None:  # the same colour for an object across frames
            return palette.instance_colours(state.prediction.track)
    if by == "EPE" and state.epe is not None:
        return palette.epe_colours(state.epe)
    if by == RESIDUAL and state.residual is not None:
        return palette.residual_colours(state.residual)
    if by.startswith(LOSS_PREFIX) and by[len(LOSS_PREFIX) :] in state.losses:
        return palette.heat(state.losses[by[len(LOSS_PREFIX) :]].per_point)
    raise ValueError(f"colour-by {by!r} is not available for frame {state.index}")


DELTA_NOTES = {
    EPE_DELTA: "points of t coloured by B's EPE − A's: blue where B is better, red where worse",
    FLOW_DIFF: "points of t coloured by ‖F_B − F_A‖ (no ground truth to say which is right)",
}


def ground_mask(state: FrameState) -> np.ndarray:
    """(N,) bool: the ground the coarse stage used, else the scene's mask."""
    g = np.asarray(state.labels.ground, bool)
    if not g.any() and state.pair.frame0.ground_mask is not None:
        return np.asarray(state.pair.frame0.ground_mask, bool)
    return g


def subsample(candidates: np.ndarray, max_count: int) -> np.ndarray:
    """Indices of the True entries of ``candidates``, at most ``max_count`` of them,
    evenly spread (deterministic, so a frame's arrows do not flicker on redraw)."""
    idx = np.flatnonzero(candidates)
    if len(idx) <= max_count:
        return idx
    return idx[np.linspace(0, len(idx) - 1, max_count).round().astype(np.int64)]


def flow_arrows(
    points: np.ndarray,
    flow: np.ndarray,
    ego: np.ndarray,
    mask: np.ndarray,
    min_length_m: float,
    max_count: int,
    colour: tuple[int, int, int],
) -> Arrows:
    """Arrows of the points of t whose motion relative to the static world (in frame t)
    is at least ``min_length_m``, among ``mask``; at most ``max_count`` (module doc)."""
    end = points + motion_vectors(points, flow, ego)
    moving = mask & (np.linalg.norm(end - points, axis=1) >= min_length_m)
    keep = subsample(moving, max_count)
    seg = np.stack([points[keep], end[keep]], axis=1).astype(np.float32)
    return Arrows(seg, np.tile(np.array(colour, np.uint8), (len(keep), 1)), int(moving.sum()))


def build_layers(state: FrameState, colour_by: str = "instance", max_arrows: int = 3000) -> Layers:
    """Every layer's arrays for one frame (layers that lack their data are left out)."""
    f0 = state.pair.frame0
    lab = state.labels
    p0 = f0.points.astype(np.float32)
    ego, source = display_motion(state)
    p1 = pc1_in_t(state, ego)
    ground = ground_mask(state)
    dyn = lab.dufo.astype(bool)
    clustered = lab.cluster > 0
    clouds = {
        "pc0": Cloud(p0, colours(state, colour_by)),
        "pc1": Cloud(p1, np.tile(np.array(palette.FRAME1, np.uint8), (len(p1), 1))),
        "ground": Cloud(p0[ground], np.tile(np.array(palette.GROUND, np.uint8), (ground.sum(), 1))),
        "psi": Cloud(p0[dyn], np.tile(np.array(palette.DYNAMIC, np.uint8), (dyn.sum(), 1))),
        "clusters": Cloud(p0[clustered], palette.instance_colours(lab.cluster[clustered])),
    }
    min_len = DYNAMIC_SPEED_MPS * state.pair.dt_s
    arrows: dict[str, Arrows] = {}
    notes = [f"t+1 is placed by the ego motion from {source}"]
    if state.prediction is not None:
        every = np.ones(f0.num_points, bool)
        arrows["flow_pred"] = flow_arrows(
            p0, state.prediction.flow, ego, every, min_len, max_arrows, palette.PRED_ARROW
        )
    else:
        notes.append("no checkpoint: no predicted flow, labels, losses or EPE")
    if state.has_ground_truth and f0.flow is not None:
        valid = f0.valid_flow_mask()
        arrows["flow_gt"] = flow_arrows(
            p0, f0.flow, ego, valid, min_len, max_arrows, palette.GT_ARROW
        )
        if state.epe is not None:
            ok = np.isfinite(state.epe)
            clouds["error"] = Cloud(p0[ok], palette.epe_colours(state.epe[ok]))
    else:
        notes.append("no ground truth in this scene: ground-truth flow, EPE and confusion hidden")
    for name, a in arrows.items():
        if a.total > len(a.segments):
            notes.append(f"{LAYER_TITLES[name]}: {len(a.segments)} of {a.total} arrows drawn")
    return Layers(clouds, arrows, notes)


def _pct(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{100 * x:.1f} %"


def motion_lines(state: FrameState, worst: int = 3) -> list[str]:
    """The status panel's lines on the frame's motion score (``FrameState.motion``: no
    flow labels, a prediction and poses; none otherwise): the share of the dynamic
    objects' points left short of their rigid fit, and the ``worst`` objects."""
    m = state.motion
    if m is None:
        return []
    out = [
        f"**motion** ({len(m.objects)} dynamic objects, each fitted rigidly to t+1)",
        f"- left > {m.threshold_m:g} m short of the fit: {_pct(m.share_short)} of "
        f"{m.points} points ({m.unverified} points without a fit)",
    ]
    return out + [f"- {o.describe()}" for o in m.worst(worst)]


def harm_lines(state: FrameState) -> list[str]:
    """The status panel's lines on the frame's harm scores (``FrameState.harm``: no flow
    labels, a prediction and poses); without them, why there are none (no lines when the
    scene has flow labels: the EPE is in the metrics)."""
    h = state.harm
    if h is None:
        if state.pair.frame0.flow is not None or state.prediction is None:
            return []
        return ["- no poses: no ‖F − F_ego‖ and no harm scores"]
    thr = ", ".join(f"{t:g}" for t in h.thresholds_m)
    out = [
        f"**harm** (no flow labels: ‖F − F_ego‖ against the poses, {h.points} non-ground "
        "points in the box)",
        f"- median {h.median_m:.3f} m, p90 {h.high_m:.3f} m",
        f"- above {thr} m: " + " / ".join(_pct(h.share_above(t)) for t in h.thresholds_m),
    ]
    if h.static is not None:
        moved = HarmConfig().harm_threshold_m  # frame_state's threshold (the default)
        out.append(f"- ψ-static moved > {moved:g} m: {_pct(h.static.share)} of "
                   f"{h.static.points} points")  # fmt: skip
        for what, bands in (("range", h.range_bands), ("height", h.height_bands)):
            shares = ", ".join(f"{b.label} {_pct(b.share)}" for b in bands or ())
            out.append(f"- by {what}: {shares}")
    if h.instances is not None:
        ids = ", ".join(str(x.instance_id) for x in h.instances)
        out.append(f"- predicted instances on ψ-static points: {len(h.instances)}"
                   + (f" (ids {ids})" if ids else ""))  # fmt: skip
    return out
