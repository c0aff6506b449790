"""Rigid-transform helpers. Poses and transforms are float64; points stay float32."""

from __future__ import annotations

import numpy as np


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply the 4x4 transform ``T`` to (N, 3) points; composed in float64, returned float32."""
    p = np.asarray(points, dtype=np.float64)
    out = p @ T[:3, :3].T + T[:3, 3]
    return out.astype(np.float32)


def make_se3(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(4, 4) float64 from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def inv_se3(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4, 4) transform without a general matrix inverse."""
    R, t = T[:3, :3], T[:3, 3]
    return make_se3(R.T, -R.T @ t)


def quat_to_mat(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices from scalar-first quaternions: (..., 4) -> (..., 3, 3), normalised."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - z * w),
            2 * (x * z + y * w),
            2 * (x * y + z * w),
            1 - 2 * (x * x + z * z),
            2 * (y * z - x * w),
            2 * (x * z - y * w),
            2 * (y * z + x * w),
            1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return R.reshape(q.shape[:-1] + (3, 3))


def rot_z(yaw: float) -> np.ndarray:
    """(3, 3) rotation about +z by ``yaw`` radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_zyx(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """(3, 3) rotation R = Rz(yaw) Ry(pitch) Rx(roll) (intrinsic z-y'-x'')."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    Ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    Rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees (geodesic distance to identity), as
    atan2(sin θ, cos θ): sin θ from the antisymmetric part, cos θ from the trace.
    arccos of the trace alone turns a matrix orthonormal only to 1e-6 (KITTI's poses)
    into a false 0.09° near the identity; the antisymmetric part carries no such error."""
    R = np.asarray(R, np.float64)[:3, :3]
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(np.degrees(np.arctan2(np.linalg.norm(axis) / 2.0, (np.trace(R) - 1.0) / 2.0)))


def ground_height(
    points: np.ndarray, ground: np.ndarray, radius_m: float = 20.0, percentile: float = 5.0
) -> float:
    """A frame's ground height (m): the median z of its ground points within ``radius_m``
    horizontally, else of all its ground points, else the ``percentile`` of every point's
    z (0 for an empty frame). Every branch moves with a vertical shift of the frame, which
    is what makes heights above it independent of where the ego origin sits (the network's
    f⁰ and the harm scores' height bands both measure from it)."""
    if len(points) == 0:
        return 0.0
    z = points[:, 2]
    if ground.any():
        near = ground & (np.hypot(points[:, 0], points[:, 1]) <= radius_m)
        return float(np.median(z[near] if near.any() else z[ground]))
    return float(np.percentile(z, percentile))
