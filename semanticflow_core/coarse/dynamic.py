"""Coarse dynamic ψ: DUFOMap ray casting, the ratio test of eq. 1, and a cluster vote.

* **DUFOMap** (the ``dufomap`` package, as SeFlow's labeller uses it): every frame's
  non-ground points are integrated with the **sensor origin** pose (world <- ego <- lidar),
  so rays start where the lidar is, not at the ego origin; free space is propagated once;
  then each frame is segmented. A point is dynamic when it lies in space observed free.
* **Ratio test** (eq. 1): ‖p_t+1 − R(p_t)‖ / ‖p_t‖ > τ_r. R is realised as the rigid ego
  motion (t -> t+1), and p_t+1 as the nearest non-ground point of t+1 to R(p_t); dividing
  by the range keeps the test fair to far points, whose neighbours are sparser. The last
  frame of a scene has no t+1 and tests against t−1 instead (R⁻¹); a one-frame scene
  uses DUFOMap alone.
* **Combination** (``combine``): 'or' (default), 'and', or either test alone.
* **Vote** (our addition; ``vote_ratio = 0`` turns it off): DBSCAN clusters the non-ground
  points; a cluster with at least ``vote_ratio`` of its points dynamic becomes dynamic
  whole, and one below it static whole. DUFOMap is precise but only flags the part of an
  object that leaves observed space, so this recovers whole objects: on simulated scenes
  it lifts the dynamic IoU from 0.74 to 0.96 (docs/coarse.md).
"""

from __future__ import annotations

import os

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..geometry import inv_se3, transform_points
from ..trace import Trace
from .cluster import voxel_dbscan
from .config import DynamicConfig


class DufoMap:
    """A DUFOMap over one sequence: ``integrate`` every frame, ``propagate`` once, then
    ``segment`` each frame. Points are given in the ego frame with the world<-ego pose
    and the ego<-lidar mount."""

    def __init__(self, cfg: DynamicConfig, threads: int = 0):
        os.environ.setdefault("GLOG_minloglevel", "2")  # the C++ side logs every call
        try:
            from dufomap import dufomap
        except ImportError as e:  # pragma: no cover - a core dependency
            raise InputError("dufomap", f"not importable ({e}); pip install dufomap") from None
        self._m = dufomap(cfg.resolution_m, cfg.d_s, cfg.d_p, num_threads=threads)
        self._propagated = False

    @staticmethod
    def _sensor(points: np.ndarray, pose: np.ndarray, mount: np.ndarray | None):
        mount = np.eye(4) if mount is None else mount
        return transform_points(inv_se3(mount), points), pose @ mount

    def integrate(self, points: np.ndarray, pose: np.ndarray, mount: np.ndarray | None) -> None:
        if len(points):
            p, T = self._sensor(points, pose, mount)
            self._m.run(p, T, cloud_transform=True)

    def propagate(self) -> None:
        self._m.oncePropagateCluster(if_propagate=True, if_cluster=False)
        self._propagated = True

    def segment(self, points: np.ndarray, pose: np.ndarray, mount: np.ndarray | None):
        """(N,) bool: points in space DUFOMap saw free."""
        assert self._propagated, "call propagate() after integrating every frame"
        if len(points) == 0:
            return np.zeros(0, dtype=bool)
        p, T = self._sensor(points, pose, mount)
        return np.asarray(self._m.segment(p, T, cloud_transform=True)).astype(bool)


def ratio_values(points0: np.ndarray, ego_motion: np.ndarray, points1: np.ndarray) -> np.ndarray:
    """(N,) ‖NN_t+1(R(p)) − R(p)‖ / ‖p‖ for each point p of t (inf when t+1 is empty)."""
    if len(points1) == 0:
        return np.full(len(points0), np.inf)
    moved = transform_points(ego_motion, points0)
    dist, _ = cKDTree(points1).query(moved, workers=-1)
    return dist / np.maximum(np.linalg.norm(points0, axis=1), 1e-3)


def combine(dufo: np.ndarray, ratio: np.ndarray | None, how: str) -> np.ndarray:
    """Combine the two tests; a missing ratio (no t+1) leaves DUFOMap's alone."""
    if ratio is None or how == "dufomap":
        return dufo
    if how == "ratio":
        return ratio
    return dufo | ratio if how == "or" else dufo & ratio


def vote(
    points: np.ndarray,
    psi: np.ndarray,
    cfg: DynamicConfig,
    dufo: np.ndarray | None = None,
    far: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Spread ψ over DBSCAN clusters of ``points`` (non-ground). Returns (ψ, cluster ids).

    A cluster is dynamic whole when at least ``vote_ratio`` of it is in ψ and, when
    ``dufo`` is given, it holds at least ``vote_min_dufomap`` DUFOMap points or at least
    ``vote_ratio_alone`` of it is in ψ; or when at least ``ratio_span_vote`` of it fails
    the ratio test against t ± ratio_span (``far``); otherwise it is static whole. The
    span test votes whole clusters only: point by point it flags the edges the ego's own
    motion hides and reveals (5.7 % of KITTI's non-ground points, against 2.9 %), a
    walker's cluster fails it nearly whole.
    """
    if cfg.vote_ratio <= 0 or len(points) == 0:
        return psi, np.full(len(points), -1)
    labels = voxel_dbscan(points, cfg.vote_eps_m, 3, cfg.vote_voxel_m)
    out = psi.copy()
    ok = labels >= 0
    if ok.any():
        n = labels.max() + 1
        size = np.bincount(labels[ok], minlength=n)
        share = np.bincount(labels[ok], weights=psi[ok], minlength=n) / size
        dynamic = share >= cfg.vote_ratio
        if dufo is not None:
            seeded = np.bincount(labels[ok], weights=dufo[ok], minlength=n) >= cfg.vote_min_dufomap
            dynamic &= seeded | (share >= cfg.vote_ratio_alone)
        if far is not None:
            far_share = np.bincount(labels[ok], weights=far[ok], minlength=n) / size
            dynamic |= far_share >= cfg.ratio_span_vote
        out[ok] = dynamic[labels[ok]]
    return out, labels


def in_range(points: np.ndarray, cfg: DynamicConfig) -> np.ndarray:
    r = np.linalg.norm(points, axis=1)
    return (r >= cfg.min_range_m) & (r <= cfg.max_range_m)


def coarse_psi(
    points: np.ndarray,
    ground: np.ndarray,
    dufo: np.ndarray,
    ratio: np.ndarray | None,
    cfg: DynamicConfig,
    trace: Trace | None = None,
    frame: int | None = None,
    ratio_far: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) bool ψ for a frame from DUFOMap's flags and the ratio values (non-ground only).

    ``dufo`` and ``ratio`` are over the non-ground points, in order; ``ratio`` is None
    without a next frame. ``ratio_far`` (``ratio_span`` > 1) are the ratio values against
    frame t ± ratio_span; a point passing either test passes the ratio test.
    """
    ng = ~ground
    keep = in_range(points[ng], cfg)
    ratio_flag = None if ratio is None else ratio > cfg.ratio_tau
    far = None if ratio_far is None else (ratio_far > cfg.ratio_span_tau) & keep
    raw = combine(dufo, ratio_flag, cfg.combine) & keep
    voted, vote_labels = vote(
        points[ng], raw, cfg, dufo & keep if cfg.combine in ("or", "and", "dufomap") else None, far
    )
    voted &= keep
    psi = np.zeros(len(points), dtype=bool)
    psi[ng] = voted
    if trace is not None:
        full = lambda a: _scatter(a, ng)  # noqa: E731 - per-point arrays for the viewer
        trace.put("coarse/dynamic", "dufomap", full(dufo), frame)
        if ratio is not None:
            trace.put("coarse/dynamic", "ratio", full(ratio.astype(np.float32)), frame)
            trace.put("coarse/dynamic", "ratio_test", full(ratio_flag), frame)
        if far is not None:
            trace.put("coarse/dynamic", "ratio_span_test", full(far), frame)
        trace.put("coarse/dynamic", "combined", full(raw), frame)
        trace.put("coarse/dynamic", "vote_clusters", full(vote_labels + 1), frame)
        trace.put("coarse/dynamic", "psi", psi, frame)
    return psi


def _scatter(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.zeros(len(mask), dtype=values.dtype)
    out[mask] = values
    return out
