"""Colours shared by every viewer (Rerun, Viser, Streamlit plots), so an instance, a
confusion class or an error level looks the same wherever a developer meets it."""

from __future__ import annotations

import numpy as np

from semanticflow_core.inspect.state import CONFUSION_NAMES, FN, FP, TN, TP, UNSCORED

BACKGROUND = (120, 120, 120)  # points in no instance / static
GROUND = (92, 84, 70)
FRAME0 = (105, 125, 160)  # points of t: a quiet blue-grey, so instances and arrows stand out
FRAME1 = (255, 170, 60)  # points of t+1
DYNAMIC = (235, 40, 40)
PRED_ARROW = (255, 255, 255)  # white: no instance colour is white
GT_ARROW = (0, 255, 140)
NAN = (45, 45, 45)
TRAJECTORY = (255, 200, 0)
# ψ by source (the ids of workbench.rerun_log.layers.PSI_NAMES): DUFOMap red, ratio test
# yellow, both deep red, the cluster vote purple, a labels file (no source) red.
DYNAMIC_SOURCES = {1: (235, 40, 40), 2: (250, 210, 0), 3: (150, 0, 0), 4: (170, 80, 255),
                   5: DYNAMIC}  # fmt: skip

CONFUSION_COLOURS = {
    TN: (150, 150, 150),
    FP: (255, 150, 0),
    FN: (220, 0, 220),
    TP: (30, 200, 60),
    UNSCORED: (60, 60, 60),
}
CONFUSION = {k: (CONFUSION_NAMES[k], CONFUSION_COLOURS[k]) for k in CONFUSION_NAMES}


def instance_colour(i: int) -> tuple[int, int, int]:
    """A stable, saturated colour for instance id ``i`` (0 = background grey).

    Hues step by the golden angle, so consecutive ids land far apart on the wheel, and
    two lightness levels alternate so neighbours differ in brightness too.
    """
    if i <= 0:
        return BACKGROUND
    h = (i * 0.618033988749895) % 1.0
    v = 1.0 if i % 2 else 0.78
    return _hsv(h, 0.85, v)


def instance_colours(ids: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colours of per-point instance ids."""
    ids = np.asarray(ids)
    uniq, inv = np.unique(ids, return_inverse=True)
    table = np.array([instance_colour(int(u)) for u in uniq], np.uint8).reshape(-1, 3)
    return table[inv.reshape(-1)]


def heat(values: np.ndarray, vmax: float | None = None, vmin: float = 0.0) -> np.ndarray:
    """(N, 3) uint8 turbo colours of ``values`` over [vmin, vmax] (NaN: dark grey).

    ``vmax`` defaults to the 99th percentile of the finite values, so one outlier does
    not wash the map out.
    """
    v = np.asarray(values, np.float64).reshape(-1)
    finite = np.isfinite(v)
    out = np.tile(np.array(NAN, np.uint8), (len(v), 1))
    if not finite.any():
        return out
    if vmax is None:
        vmax = float(np.percentile(v[finite], 99))
    span = max(vmax - vmin, 1e-9)
    x = np.clip((v[finite] - vmin) / span, 0.0, 1.0)
    out[finite] = _turbo(x)
    return out


def diverging(values: np.ndarray, vmax: float) -> np.ndarray:
    """(N, 3) uint8: blue below zero, white at zero, red above, saturated at ±``vmax``
    (NaN: dark grey). The A/B delta's map: blue where B is better."""
    v = np.asarray(values, np.float64).reshape(-1)
    out = np.tile(np.array(NAN, np.uint8), (len(v), 1))
    ok = np.isfinite(v)
    x = np.clip(v[ok] / max(vmax, 1e-9), -1.0, 1.0)[:, None]
    white = np.array([235.0, 235.0, 235.0])
    blue, red = np.array([40.0, 90.0, 235.0]), np.array([225.0, 35.0, 35.0])
    out[ok] = np.where(x < 0, white + (-x) * (blue - white), white + x * (red - white)).astype(
        np.uint8
    )
    return out


def confusion_colours(classes: np.ndarray) -> np.ndarray:
    table = np.array([CONFUSION_COLOURS[k] for k in sorted(CONFUSION_COLOURS)], np.uint8)
    return table[np.asarray(classes, np.int64)]


def _hsv(h: float, s: float, v: float) -> tuple[int, int, int]:
    import colorsys

    r, g, b = colorsys.hsv_to_rgb(h, s, v)
    return int(r * 255), int(g * 255), int(b * 255)


def _turbo(x: np.ndarray) -> np.ndarray:
    # Google's polynomial approximation of turbo: no matplotlib import on the hot path.
    x = np.clip(x, 0.0, 1.0)[:, None]
    r = np.array([0.13572138, 4.61539260, -42.66032258, 132.13108234, -152.94239396, 59.28637943])
    g = np.array([0.09140261, 2.19418839, 4.84296658, -14.18503333, 4.27729857, 2.82956604])
    b = np.array([0.10667330, 12.64194608, -60.58204836, 110.36276771, -89.90310912, 27.34824973])
    powers = x ** np.arange(6)[None, :]
    rgb = np.stack([powers @ r, powers @ g, powers @ b], axis=1)
    return (np.clip(rgb, 0.0, 1.0) * 255).astype(np.uint8)


# The error map: inferno from 0.3 to 1 (sampled from matplotlib at 11 even steps), so
# an error of 0 is a dim magenta that still shows on the viewers' dark background and the
# top is near white; its luminance rises at every step, so brighter is always worse.
_ERROR_RAMP = np.array(
    [[106, 23, 110], [135, 33, 107], [163, 44, 97], [191, 57, 82], [215, 75, 63],
     [234, 99, 42], [246, 128, 19], [252, 161, 8], [250, 196, 42], [242, 230, 97],
     [252, 255, 164]], np.float64,
)  # fmt: skip


def error_ramp(values: np.ndarray, vmax: float) -> np.ndarray:
    """(N, 3) uint8 colours of errors in metres: dark at 0, brightening steadily to
    ``vmax`` and saturated above (NaN: dark grey). The map of every per-point flow error
    (EPE, ``‖F − F_ego‖``), in every viewer."""
    v = np.asarray(values, np.float64).reshape(-1)
    out = np.tile(np.array(NAN, np.uint8), (len(v), 1))
    ok = np.isfinite(v)
    x = np.clip(v[ok] / max(vmax, 1e-9), 0.0, 1.0) * (len(_ERROR_RAMP) - 1)
    k = np.minimum(x.astype(np.int64), len(_ERROR_RAMP) - 2)
    w = (x - k)[:, None]
    out[ok] = np.round(_ERROR_RAMP[k] * (1 - w) + _ERROR_RAMP[k + 1] * w).astype(np.uint8)
    return out


def epe_colours(epe: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colours of per-point EPE on the scale both viewers share."""
    from .frame_geometry import EPE_MAX_M

    return error_ramp(epe, EPE_MAX_M)


def residual_colours(residual: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colours of per-point ``‖F − F_ego‖`` (``FrameState.residual``): the
    EPE's map, dark at 0 and brightest from ``RESIDUAL_MAX_M`` (0.3 m) up."""
    from .frame_geometry import RESIDUAL_MAX_M

    return error_ramp(residual, RESIDUAL_MAX_M)


def delta_colours(delta: np.ndarray, kind: str) -> np.ndarray:
    """(N, 3) uint8 colours of the A/B delta (``inspect.compare.ab_delta``) on the scale
    both viewers share: diverging for B's EPE − A's (blue where B is better), a heat map
    for ‖F_B − F_A‖."""
    from semanticflow_core.inspect.compare import EPE_DELTA

    from .frame_geometry import DELTA_MAX_M

    if kind == EPE_DELTA:
        return diverging(delta, DELTA_MAX_M)
    return heat(delta, vmax=DELTA_MAX_M)
