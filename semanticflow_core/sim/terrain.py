"""The simulated street's ground: a plane with slope, smooth undulation and raised
sidewalks (its own module, so the street furniture that stands on it and the world that
lays it out both import it, and not each other)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..geometry import make_se3, rot_zyx
from .mesh import Mesh, heightfield

#: Half the width of the crossing street, where the sidewalks' curbs stop.
CROSS_HALF_WIDTH_M = 7.0


@dataclass(frozen=True)
class Terrain:
    """Ground height h(x, y): a plane with slope, smooth undulation and raised sidewalks."""

    slope: float
    cross_slope: float
    amps: np.ndarray  # (K,) undulation amplitudes
    wave: np.ndarray  # (K, 2) wave vectors (rad/m)
    phase: np.ndarray  # (K,)
    road_half_width: float
    x_cross: float
    curb_m: float = 0.15

    def height(self, x: npt.ArrayLike, y: npt.ArrayLike) -> np.ndarray:
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        h = self.slope * x + self.cross_slope * y
        h = h + np.sum(
            self.amps
            * np.sin(
                np.multiply.outer(x, self.wave[:, 0])
                + np.multiply.outer(y, self.wave[:, 1])
                + self.phase
            ),
            axis=-1,
        )
        off_road = (np.abs(y) > self.road_half_width) & (
            np.abs(x - self.x_cross) > CROSS_HALF_WIDTH_M
        )
        return h + self.curb_m * off_road

    def gradient(self, x: float, y: float, eps: float = 0.25) -> tuple[float, float]:
        """Finite-difference (dh/dx, dh/dy), smoothed over ``eps`` so curbs do not jolt."""
        gx = (self.height(x + eps, y) - self.height(x - eps, y)) / (2 * eps)
        gy = (self.height(x, y + eps) - self.height(x, y - eps)) / (2 * eps)
        return float(gx), float(gy)

    def pose(self, x: float, y: float, yaw: float) -> np.ndarray:
        """(4, 4) world pose standing on the terrain at (x, y), heading ``yaw``, tilted to
        the local slope (pitch from the gradient along the heading, roll across it)."""
        gx, gy = self.gradient(x, y)
        c, s = np.cos(yaw), np.sin(yaw)
        along, left = gx * c + gy * s, -gx * s + gy * c
        R = rot_zyx(yaw, -np.arctan(along), np.arctan(left))
        return make_se3(R, np.array([x, y, float(self.height(x, y))]))

    def mesh(
        self, x0: float, x1: float, y0: float, y1: float, step: float = 1.0, sharp: bool = False
    ) -> Mesh:
        """The ground over [x0, x1] x [y0, y1] on a ``step`` grid; ``sharp`` adds grid lines
        1 cm either side of the curb lines, so the curb is a vertical step, not a ramp."""
        xs = np.arange(x0, x1 + step, step)
        ys = np.arange(y0, y1 + step, step)
        if sharp:
            e, c, r = 0.01, CROSS_HALF_WIDTH_M, self.road_half_width
            xs = np.union1d(xs, self.x_cross + np.array([-c - e, -c + e, c - e, c + e]))
            ys = np.union1d(ys, np.array([-r - e, -r + e, r - e, r + e]))
        X, Y = np.meshgrid(xs, ys)
        return heightfield(xs, ys, self.height(X, Y))
