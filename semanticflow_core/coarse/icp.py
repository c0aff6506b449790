"""Point-to-plane ICP with a Tukey kernel, reproducible to the last bit.

open3d's ``registration_icp`` sums its normal equations in parallel in whatever order its
threads finish, so the same call gives transforms 1e-18–1e-17 apart from one run to the
next, even on one thread. Labels made on a Ray cluster could then never equal the serial
run's byte for byte (issue 13). This is the same algorithm, open3d's steps one for one.
The correspondences come from scipy's KD-tree, queried on one thread. The sums come from
``np.einsum`` in one thread, always in the same order.

Each iteration moves the source by the current transform and pairs every source point
with its nearest target within ``max_corr``. The residual is the distance to the
target's tangent plane, r = (p − q)·n, weighted by Tukey's w(r) = (1 − (r/k)²)² inside
``k`` (0 outside). One Gauss–Newton step then solves for the small rotation and
translation, with ∂r/∂ω = p × n and ∂r/∂t = n. The step is applied as
Rz(γ)·Ry(β)·Rx(α) and a translation, as open3d's ``TransformVector6dToMatrix4d`` does.
A level stops when fitness and inlier RMSE change by less than ``converged`` (absolute,
as open3d's criteria), or after ``iterations``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import make_se3, rot_zyx


@dataclass(frozen=True)
class IcpResult:
    """One ICP run.

    Attributes:
        transform: (4, 4) source -> target.
        fitness: share of the source points with a target within ``max_corr``.
        inlier_rmse: RMS distance of those pairs (m).
        pairs: (K, 2) int indices (source, target) of the last correspondences.
    """

    transform: np.ndarray
    fitness: float
    inlier_rmse: float
    pairs: np.ndarray


def _match(tree: cKDTree, moved: np.ndarray, max_corr: float, workers: int = 1):
    # scipy splits the queries between workers by point: the answers do not depend on it.
    dist, j = tree.query(moved, distance_upper_bound=max_corr, workers=workers)
    ok = np.isfinite(dist)
    i = np.flatnonzero(ok)
    d = dist[ok]
    fitness = len(i) / max(len(moved), 1)
    rmse = float(np.sqrt(np.mean(d * d))) if len(i) else 0.0
    return i, j[ok], fitness, rmse


def point_to_plane_icp(
    src: np.ndarray,
    dst: np.ndarray,
    normals: np.ndarray,
    init: np.ndarray,
    max_corr: float,
    kernel: float,
    iterations: int,
    converged: float,
    step_converged: float = 0.0,
    workers: int = 1,
) -> IcpResult:
    """Register ``src`` (N, 3) onto ``dst`` (M, 3) with target ``normals`` (M, 3).

    ``step_converged`` > 0 also ends the level when a step turns by less than that (rad)
    and moves by less than that (m); ``workers`` threads answer the KD-tree queries."""
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    tree = cKDTree(dst)
    T = np.array(init, np.float64)
    moved = src @ T[:3, :3].T + T[:3, 3]
    i, j, fitness, rmse = _match(tree, moved, max_corr, workers)
    for _ in range(iterations):
        if len(i) < 6:
            break
        p, q, n = moved[i], dst[j], normals[j]
        r = np.einsum("ij,ij->i", p - q, n)
        w = np.where(np.abs(r) < kernel, (1.0 - (r / kernel) ** 2) ** 2, 0.0)
        jac = np.concatenate([np.cross(p, n), n], axis=1)  # (K, 6)
        a = np.einsum("ki,k,kj->ij", jac, w, jac)
        b = -np.einsum("ki,k,k->i", jac, w, r)
        try:
            x = np.linalg.solve(a, b)
        except np.linalg.LinAlgError:
            break
        T = make_se3(rot_zyx(x[2], x[1], x[0]), x[3:]) @ T  # open3d's ZYX step
        moved = src @ T[:3, :3].T + T[:3, 3]
        prev = (fitness, rmse)
        i, j, fitness, rmse = _match(tree, moved, max_corr, workers)
        if abs(prev[0] - fitness) < converged and abs(prev[1] - rmse) < converged:
            break
        if np.abs(x).max() < step_converged:
            break
    return IcpResult(T, fitness, rmse, np.stack([i, j], axis=1))
