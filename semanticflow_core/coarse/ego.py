"""Ego motion F_ego: coarse-to-fine registration of the static points of t onto t+1's
(ground included), initialised from the poses when the scene has them (:class:`EgoConfig`).

``engine = 'small_gicp'`` (default): small_gicp's GICP at ``gicp_voxel_m`` does the
coarse work, then our finest point-to-plane level with its Tukey kernel sets the
accuracy. small_gicp alone misses 2 cm on KITTI and is 5x less accurate on the simulator
(it has no robust kernel); with our level after it, it is as accurate as ``'own'``
(our levels only) and takes 0.55-0.65 of its time (docs/coarse.md). Our levels: open3d
downsamples and estimates the normals; the iterations are :mod:`.icp`'s. Both engines
give the same transform on every run with ``threads = 1`` (open3d's own ICP differs in
the last bits from run to run; small_gicp's sums come in thread order with more threads).

Two choices keep ICP from aligning the sensor's rings instead of the surfaces: only points
within ``max_range_m`` take part, and only target points whose neighbourhood is a surface
(``min_planarity``). Far away, a 32-beam sensor's rings lie further apart than the normal's
radius, so each neighbourhood is one stretch of ring: a line, whose "normal" holds the
rings of t and t+1 together. Since the rings move with the sensor, that pulls the estimate
toward no motion: with every point, a 0.27° pitch change came out as 0.05° (docs/coarse.md).

Fallback: ICP is rejected when too few points match (``min_fitness``), when it fails to
run (too few points), or when it lands farther than ``max_pose_deviation_m`` from the
pose's answer; the pose's ego motion is used then, or, without poses, the previous
pair's estimate (constant velocity), or identity for the first pair, with a warning.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from ..trace import Trace
from .config import EgoConfig
from .icp import point_to_plane_icp

# small_gicp's covariances: this many nearest neighbours per point.
_GICP_NEIGHBOURS = 20


@dataclass(frozen=True)
class EgoEstimate:
    """ICP's answer for one pair.

    Attributes:
        transform: (4, 4) float64 mapping t's coordinates into t+1's.
        source: 'icp', or the fallback used: 'pose', 'previous', 'identity'.
        fitness: share of t's downsampled points with a correspondence (0..1).
        rmse: RMS distance of the inlier correspondences (m).
    """

    transform: np.ndarray
    source: str
    fitness: float
    rmse: float


def _near(points: np.ndarray, max_range_m: float) -> np.ndarray:
    return points[np.einsum("ij,ij->i", points, points) <= max_range_m**2]


def _planar(cloud: o3d.geometry.PointCloud, share: float) -> o3d.geometry.PointCloud:
    """The points of ``cloud`` whose covariance's middle eigenvalue is ≥ ``share`` of its
    largest: surfaces, not lines."""
    if share <= 0:
        return cloud
    ev = np.linalg.eigvalsh(np.asarray(cloud.covariances))  # ascending
    return cloud.select_by_index(np.flatnonzero(ev[:, 1] >= share * ev[:, 2]).tolist())


def _cloud(points: np.ndarray, voxel: float) -> o3d.geometry.PointCloud:
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    return pc.voxel_down_sample(voxel)


def _own_level(src: np.ndarray, dst: np.ndarray, T: np.ndarray, cfg: EgoConfig, level: int):
    """One level of our point-to-plane ICP: (result, source points, target cloud)."""
    coarse = cfg.levels - 1 - level
    voxel = cfg.voxel_m * 2.2**coarse
    # The finest level moves every k-th point only: its voxels are about as small as the
    # gaps between points, so the source's share counts there alone.
    s = np.asarray(_cloud(src if coarse else src[:: cfg.source_every], voxel).points)
    d = _cloud(dst, voxel)
    # Normals need a radius wider than the gap between LiDAR rings, whatever the voxel.
    near = o3d.geometry.KDTreeSearchParamHybrid(radius=max(0.8, 3 * voxel), max_nn=30)
    d.estimate_covariances(near)
    d.estimate_normals(near)  # from the covariances just estimated
    d = _planar(d, cfg.min_planarity)
    res = point_to_plane_icp(
        s,
        np.asarray(d.points),
        np.asarray(d.normals),
        T,
        cfg.max_corr_m / 2.2**level,
        cfg.kernel_m * 3.0**coarse,
        cfg.iterations,
        cfg.converged,
        cfg.step_converged,
        cfg.threads,
    )
    return res, s, d


def _small_gicp(src: np.ndarray, dst: np.ndarray, T: np.ndarray, cfg: EgoConfig) -> np.ndarray:
    """small_gicp's GICP at ``gicp_voxel_m``, correspondences within ``max_corr_m``, each
    point's covariance from its ``_GICP_NEIGHBOURS`` nearest. It has no robust kernel, so
    the finest level, which sets the accuracy, stays ours (docs/coarse.md)."""
    import small_gicp

    src, dst = src.astype(np.float64), dst.astype(np.float64)
    d, tree = small_gicp.preprocess_points(dst, cfg.gicp_voxel_m, _GICP_NEIGHBOURS, cfg.threads)
    s, _ = small_gicp.preprocess_points(src, cfg.gicp_voxel_m, _GICP_NEIGHBOURS, cfg.threads)
    res = small_gicp.align(
        d,
        s,
        tree,
        T,
        registration_type="GICP",
        max_correspondence_distance=cfg.max_corr_m,
        num_threads=cfg.threads,
        max_iterations=cfg.iterations,
    )
    return np.asarray(res.T_target_source)


def icp_ego_motion(
    src: np.ndarray,
    dst: np.ndarray,
    cfg: EgoConfig,
    init: np.ndarray | None = None,
    pose_motion: np.ndarray | None = None,
    fallback: np.ndarray | None = None,
    trace: Trace | None = None,
    frame: int | None = None,
    index: int | None = None,
) -> EgoEstimate:
    """Register ``src`` (static points of t) onto ``dst`` (static points of t+1).

    ``init`` seeds ICP (default: ``pose_motion``, else ``fallback``, else identity);
    ``pose_motion`` is the poses' answer, used to reject a diverged ICP and as the first
    fallback; ``fallback`` is used when there are no poses.
    """
    seed = init if init is not None else pose_motion if pose_motion is not None else fallback
    seed = np.eye(4) if seed is None else seed
    # The target reaches one correspondence distance further: points of t near the edge
    # keep their matches.
    src, dst = _near(src, cfg.max_range_m), _near(dst, cfg.max_range_m + cfg.max_corr_m)
    reason = ""
    if len(src) < 30 or len(dst) < 30:
        reason = f"too few static points ({len(src)}, {len(dst)})"
    else:
        T = seed
        own_from = 0  # the first of our levels
        if cfg.engine == "small_gicp":  # small_gicp's GICP, then our finest level
            coarse = _small_gicp(src, dst, T, cfg)
            T = coarse if np.isfinite(coarse).all() else T  # a degenerate GICP keeps the seed
            own_from = cfg.levels - 1
        for level in range(own_from, cfg.levels):
            res, s, d = _own_level(src, dst, T, cfg, level)
            T = res.transform
        if trace is not None:
            corr = res.pairs
            sp = s[corr[:, 0]] if len(corr) else np.zeros((0, 3))
            dp = np.asarray(d.points)[corr[:, 1]] if len(corr) else np.zeros((0, 3))
            normals = np.asarray(d.normals)[corr[:, 1]] if len(corr) else np.zeros((0, 3))
            moved = sp @ T[:3, :3].T + T[:3, 3]
            trace.put("coarse/ego", "source_points", sp.astype(np.float32), frame)
            trace.put("coarse/ego", "target_points", dp.astype(np.float32), frame)
            # What ICP minimised: the distance to the target's tangent plane.
            trace.put(
                "coarse/ego", "residual", np.abs(np.sum((moved - dp) * normals, axis=1)), frame
            )
            trace.put("coarse/ego", "distance", np.linalg.norm(moved - dp, axis=1), frame)
        deviation = (
            np.linalg.norm(T[:3, 3] - pose_motion[:3, 3]) if pose_motion is not None else 0.0
        )
        if res.fitness < cfg.min_fitness:
            reason = f"fitness {res.fitness:.2f} < {cfg.min_fitness}"
        elif deviation > cfg.max_pose_deviation_m:
            reason = f"{deviation:.2f} m from the pose's answer"
        else:
            out = EgoEstimate(T, "icp", float(res.fitness), float(res.inlier_rmse))
            _trace_result(trace, frame, out)
            return out
    if pose_motion is not None:
        out = EgoEstimate(pose_motion, "pose", 0.0, float("nan"))
    elif fallback is not None:
        out = EgoEstimate(fallback, "previous", 0.0, float("nan"))
    else:
        out = EgoEstimate(np.eye(4), "identity", 0.0, float("nan"))
    where = "" if index is None else f"frame {index} to {index + 1}: "  # which pair, by index
    warnings.warn(
        f"{where}ICP rejected ({reason}); using the {out.source} ego motion", stacklevel=2
    )
    _trace_result(trace, frame, out)
    return out


def _trace_result(trace: Trace | None, frame: int | None, e: EgoEstimate) -> None:
    if trace is not None:
        trace.put("coarse/ego", "transform", e.transform, frame)
        trace.put("coarse/ego", "fitness", e.fitness, frame)
        trace.put("coarse/ego", "rmse", e.rmse, frame)
        trace.put("coarse/ego", "source", e.source, frame)
