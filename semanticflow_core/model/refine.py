"""Rigid refinement of the network's flow (``infer --refine rigid``), beyond the paper.

Each predicted instance that moves (its mean flow beyond the ego flow is at least
``min_motion_m``) is treated as one rigid body: the rigid motion closest to its predicted
flow (Kabsch) seeds a point-to-point ICP (open3d) from its frame-t points to frame t+1's
non-ground points near where the flow put them; when the fit holds (fitness at least
``min_fitness``, and it stays within ``max_change_m`` of the network's flow) the
instance's flow is replaced by the fitted motion. Everything else keeps the network's
flow. The raw network is what the paper's targets are about; this is an option on top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from ..config import Config, param

_reg = o3d.pipelines.registration


@dataclass(frozen=True)
class RefineConfig(Config):
    """When an instance counts as moving, and when its ICP fit is accepted."""

    min_motion_m: float = param(
        0.05, "least mean |F − F_ego| of an instance to refine it (m per frame)", lo=0.0, hi=10.0
    )
    min_points: int = param(10, "least points of an instance to refine it", lo=3, hi=10**6)
    max_corr_m: float = param(0.3, "ICP correspondence distance (m)", lo=0.01, hi=5.0)
    iterations: int = param(30, "ICP iterations", lo=1, hi=1000)
    min_fitness: float = param(0.5, "least ICP fitness to accept the fit", lo=0.0, hi=1.0)
    max_change_m: float = param(
        0.5, "largest mean change from the network's flow the fit may make (m)", lo=0.0, hi=10.0
    )


@dataclass(frozen=True)
class Refinement:
    flow: np.ndarray  # (N, 3) float32
    refined: np.ndarray  # (K,) instance ids whose flow was replaced by the fit


def rigid_fit(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(4, 4) least-squares rigid motion taking ``src`` onto ``dst`` (Kabsch, no
    reflection)."""
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cd - R @ cs
    return T


def refine_rigid(
    pc0: np.ndarray,
    pc1: np.ndarray,
    flow: np.ndarray,
    label: np.ndarray,
    ego_flow: np.ndarray,
    seen1: np.ndarray | None = None,
    cfg: RefineConfig = RefineConfig(),
) -> Refinement:
    """``flow`` with every moving instance of ``label`` (> 0) replaced by its ICP fit to
    ``pc1`` (only the points ``seen1``, e.g. non-ground, when given)."""
    out = flow.astype(np.float64)
    target = pc1[seen1] if seen1 is not None else pc1
    target = target.astype(np.float64)
    refined = []
    for k in np.unique(label[label > 0]):
        sel = np.flatnonzero(label == k)
        if len(sel) < cfg.min_points:
            continue
        if np.linalg.norm(flow[sel] - ego_flow[sel], axis=1).mean() < cfg.min_motion_m:
            continue
        src = pc0[sel].astype(np.float64)
        moved = src + out[sel]
        near = np.all(
            (target >= moved.min(0) - 2 * cfg.max_corr_m)
            & (target <= moved.max(0) + 2 * cfg.max_corr_m),
            axis=1,
        )
        if near.sum() < cfg.min_points:
            continue
        init = rigid_fit(src, moved)
        res = _reg.registration_icp(
            o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src)),
            o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target[near])),
            cfg.max_corr_m,
            init,
            _reg.TransformationEstimationPointToPoint(),
            _reg.ICPConvergenceCriteria(max_iteration=cfg.iterations),
        )
        T = np.asarray(res.transformation)
        fitted = src @ T[:3, :3].T + T[:3, 3] - src
        change = np.linalg.norm(fitted - out[sel], axis=1).mean()
        if res.fitness >= cfg.min_fitness and change <= cfg.max_change_m:
            out[sel] = fitted
            refined.append(int(k))
    return Refinement(out.astype(np.float32), np.array(refined, np.int64))
