"""Ground segmentation: the scene's mask when it has one, else a grid fallback.

Patchwork++ (``method = 'patchwork'``, the ``pypatchworkpp`` package with its default
parameters) is the other fallback: it fits ground planes per zone of a concentric grid
around the sensor, so it needs the points in the sensor's frame and the sensor's height
above the ground, both from the frame's ``sensor_pose`` (without one the points are taken
as the sensor's and the height as Patchwork++'s default, 1.723 m, KITTI's). On simulated
and AV2 sweeps it is not better than the grid (docs/coarse.md), so 'auto' uses the grid.

Fallback ('grid'): the local ground height of a bird's-eye-view cell is the lowest return
within ``window_cells`` × ``window_cells`` cells around it; a point is ground when it lies
less than ``height_m`` above that. It handles slopes and curbs (the window is a few
metres) and objects narrower than the window (cars, people). Its known failure is the
inside of a footprint wider than the window with no ground returns (a large truck close
by), whose lowest parts then count as ground.
"""

from __future__ import annotations

import os

import numpy as np

from ..data.frame import Frame
from ..geometry import inv_se3, transform_points
from ..trace import Trace
from .config import GroundConfig


def grid_ground(points: np.ndarray, cfg: GroundConfig) -> np.ndarray:
    """(N,) bool ground mask from the local lowest surface (see module docstring)."""
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    ij = np.floor(points[:, :2] / cfg.cell_m).astype(np.int64)
    ij -= ij.min(axis=0)
    shape = tuple(ij.max(axis=0) + 1)
    lowest = np.full(shape, np.inf)
    np.minimum.at(lowest, (ij[:, 0], ij[:, 1]), points[:, 2])
    r = cfg.window_cells // 2
    padded = np.pad(lowest, r, constant_values=np.inf)
    local = np.full(shape, np.inf)
    for dx in range(2 * r + 1):  # a min filter, window² shifted views
        for dy in range(2 * r + 1):
            np.minimum(local, padded[dx : dx + shape[0], dy : dy + shape[1]], out=local)
    return points[:, 2] - local[ij[:, 0], ij[:, 1]] < cfg.height_m


def _patchwork(sensor_height_m: float | None):
    """A new Patchwork++ (20 µs): it adapts its thresholds to the frames it has seen, so a
    shared one would make a frame's ground depend on what this process labelled before."""
    import pypatchworkpp

    params = pypatchworkpp.Parameters()
    if sensor_height_m is not None:
        params.sensor_height = sensor_height_m
    # Its constructor prints a line on the C++ stdout: keep it off the user's terminal.
    out = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            return pypatchworkpp.patchworkpp(params)
    finally:
        os.dup2(out, 1)
        os.close(out)


def patchwork_ground(points: np.ndarray, sensor_pose: np.ndarray | None) -> np.ndarray:
    """(N,) bool ground mask by Patchwork++ (see the module docstring)."""
    mask = np.zeros(len(points), dtype=bool)
    if len(points) == 0:
        return mask
    height = None
    p = points.astype(np.float64)
    if sensor_pose is not None:
        p = transform_points(inv_se3(sensor_pose), p)
        height = float(sensor_pose[2, 3])
    pw = _patchwork(height)
    pw.estimateGround(np.hstack([p, np.zeros((len(p), 1))]))
    mask[np.asarray(pw.getGroundIndices(), dtype=np.int64)] = True
    return mask


def ground_mask(frame: Frame, cfg: GroundConfig, trace: Trace | None = None) -> np.ndarray:
    """(N,) bool ground mask of ``frame`` by ``cfg.method``."""
    method = cfg.method
    if method == "auto":
        method = "grid" if frame.ground_mask is None else "scene"
    if method == "scene":
        if frame.ground_mask is None:
            raise ValueError("ground method 'scene' but the frame has no ground_mask")
        mask = frame.ground_mask.astype(bool)
    elif method == "patchwork":
        mask = patchwork_ground(frame.points, frame.sensor_pose)
    else:
        mask = grid_ground(frame.points, cfg)
    if trace is not None:
        trace.put("coarse/ground", "mask", mask, frame.timestamp_ns)
        trace.put("coarse/ground", "method", method, frame.timestamp_ns)
    return mask
