"""Pure array preparation for the Rerun layers (no rerun import): which points, where,
and which arrows, so tests can recompute exactly what the logger sent."""

from __future__ import annotations

import numpy as np

from semanticflow_core.inspect import FrameState
from semanticflow_core.inspect.state import UNSCORED

from .. import palette
from ..frame_geometry import RESIDUAL_MAX_M, motion_vectors
from .config import LogConfig

# ψ's sources: the class ids of world/ego/coarse/dynamic.
PSI_DUFOMAP, PSI_RATIO, PSI_BOTH, PSI_VOTE, PSI_FILE = 1, 2, 3, 4, 5
PSI_NAMES = {
    PSI_DUFOMAP: "DUFOMap only",
    PSI_RATIO: "ratio test only",
    PSI_BOTH: "DUFOMap and ratio test",
    PSI_VOTE: "added by the cluster vote",
    PSI_FILE: "ψ (labels file: no source)",
}


#: ``world/ego/flow/residual`` draws ‖F − F_ego‖ as a class per centimetre (ids 1..30 for
#: [0, 1), [1, 2) ... [29, 30) cm, 31 for 0.3 m and above), coloured by the EPE's map at
#: the bin's centre: 2 bytes a point instead of a colour and a value (8), so the default
#: recording keeps within its 40 bytes a point, and hovering a point still names its bin.
RESIDUAL_BIN_M = 0.01
_RESIDUAL_BINS = int(round(RESIDUAL_MAX_M / RESIDUAL_BIN_M))


def residual_classes(residual: np.ndarray) -> np.ndarray:
    """(N,) uint16 class ids of ‖F − F_ego‖ values (m): 1 + the centimetre below the
    value, 31 from 0.3 m up (:data:`RESIDUAL_BIN_M`)."""
    k = np.floor(np.asarray(residual, np.float64) / RESIDUAL_BIN_M)
    return (np.clip(k, 0, _RESIDUAL_BINS) + 1).astype(np.uint16)


def residual_legend() -> dict[int, tuple[str, tuple[int, int, int]]]:
    """id -> (label, colour) of :func:`residual_classes`: the bin and the colour of its
    centre on ``palette.residual_colours`` (the top class has the top colour)."""
    cm = lambda k: f"{k * RESIDUAL_BIN_M * 100:g}"  # noqa: E731
    centres = (np.arange(_RESIDUAL_BINS + 1) + 0.5) * RESIDUAL_BIN_M
    colours = palette.residual_colours(np.minimum(centres, RESIDUAL_MAX_M))
    out = {}
    for k in range(_RESIDUAL_BINS + 1):
        label = (f"‖F − F_ego‖ {cm(k)}–{cm(k + 1)} cm" if k < _RESIDUAL_BINS
                 else f"‖F − F_ego‖ ≥ {cm(k)} cm")  # fmt: skip
        r, g, b = (int(c) for c in colours[k])
        out[k + 1] = (label, (r, g, b))
    return out


def arrow_vectors(
    points: np.ndarray, flow: np.ndarray, motion: np.ndarray, cfg: LogConfig
) -> np.ndarray:
    """What an arrow from each point shows (see ``LogConfig.arrows``): 'motion', where the
    point goes in t's coordinates under the frame's display motion
    (:mod:`workbench.frame_geometry`), so a static point's arrow has zero length; 'raw',
    the flow itself."""
    if cfg.arrows == "raw":
        return np.asarray(flow, np.float32)
    return motion_vectors(points, flow, motion)


def arrow_selection(vectors: np.ndarray, cfg: LogConfig) -> np.ndarray:
    """Indices of the arrows drawn: every ``arrow_every``-th of those at least
    ``arrow_min_m`` long (deterministic, so t and its GRU iterations draw the same)."""
    long = np.flatnonzero(np.linalg.norm(vectors, axis=1) >= cfg.arrow_min_m)
    return long[:: cfg.arrow_every]


def psi_sources(state: FrameState) -> np.ndarray:
    """(N,) ψ class per point (0 = not dynamic): which test flagged it (module ids)."""
    psi = state.labels.dufo.astype(bool)
    out = np.zeros(len(psi), np.uint8)
    rec = state.trace.stage("coarse/dynamic", state.timestamp_ns)
    if "dufomap" not in rec:
        out[psi] = PSI_FILE
        return out
    d = rec["dufomap"].astype(bool)
    r = rec.get("ratio_test", np.zeros_like(d)).astype(bool)
    out[psi & d & ~r] = PSI_DUFOMAP
    out[psi & r & ~d] = PSI_RATIO
    out[psi & d & r] = PSI_BOTH
    out[psi & ~d & ~r] = PSI_VOTE
    return out


def scored(state: FrameState) -> np.ndarray:
    """(N,) bool: the points the error layers draw, those the confusion scores (valid
    ground truth, not ground): ground would bury the errors under 60 % of the points."""
    if state.confusion is None:
        return np.zeros(state.pair.frame0.num_points, bool)
    return state.confusion != UNSCORED


def ids_in(*arrays: np.ndarray) -> list[int]:
    """The positive ids present in any of ``arrays``, sorted."""
    ids: set[int] = set()
    for a in arrays:
        if a is not None:
            ids.update(int(i) for i in np.unique(a) if i > 0)
    return sorted(ids)
