"""A spinning multi-beam LiDAR cast through open3d's RaycastingScene.

The sweep is treated as instantaneous (no rolling shutter): every ray of a frame is
fired at the frame's timestamp, so the ground truth is exact for the points as stored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from .config import LidarConfig
from .mesh import Mesh


def beam_directions(cfg: LidarConfig) -> np.ndarray:
    """(beams * azimuth_steps, 3) unit ray directions in the sensor frame (x forward)."""
    elev = np.radians(np.linspace(cfg.fov_down_deg, cfg.fov_up_deg, cfg.beams))
    azim = np.arange(cfg.azimuth_steps) * (2 * np.pi / cfg.azimuth_steps)
    E, A = np.meshgrid(elev, azim, indexing="ij")
    return np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)


@dataclass(frozen=True)
class Hits:
    """Nearest hit per ray. ``t`` is inf where nothing was hit."""

    t: np.ndarray  # (R,) float32 distance along the ray
    geometry: np.ndarray  # (R,) uint32 geometry id (INVALID_ID where no hit)
    primitive: np.ndarray  # (R,) uint32 triangle index within that geometry
    normal: np.ndarray  # (R, 3) float32 surface normal


class MeshScene:
    """A RaycastingScene over a few meshes, each given a geometry id."""

    INVALID = o3d.t.geometry.RaycastingScene.INVALID_ID

    def __init__(self, meshes: list[Mesh]):
        self.scene = o3d.t.geometry.RaycastingScene()
        self.ids = [
            self.scene.add_triangles(
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(m.vertices, np.float32)),
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(m.triangles, np.uint32)),
            )
            for m in meshes
            if len(m.triangles)
        ]

    def cast(self, origin: np.ndarray, directions: np.ndarray) -> Hits:
        rays = np.empty((len(directions), 6), dtype=np.float32)
        rays[:, :3] = origin
        rays[:, 3:] = directions
        if not self.ids:
            n = len(directions)
            return Hits(
                np.full(n, np.inf, np.float32),
                np.full(n, self.INVALID, np.uint32),
                np.zeros(n, np.uint32),
                np.zeros((n, 3), np.float32),
            )
        ans = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        return Hits(
            ans["t_hit"].numpy(),
            ans["geometry_ids"].numpy(),
            ans["primitive_ids"].numpy(),
            ans["primitive_normals"].numpy(),
        )
