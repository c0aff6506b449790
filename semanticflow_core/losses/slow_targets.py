"""Slow movers measured over several frames (beyond the paper; after TeFlow's
multi-frame supervision): their cluster targets, and the walkers ψ missed.

A walker moves 0.13 m a sweep. Fitted rigidly to t+1 alone (:mod:`.rigid_targets`), its
cluster's target is noise: on 6 training scenes (family 11000) the moving pedestrian
points in ψ clusters got targets 0.27 m from their true flow, farther than no motion at
all (0.14 m), so the least-squares answer the network learnt was no motion
(docs/experiments/2026-12-24-slow-targets.md). Over ±4 frames the same walker has moved
0.5 m, well beyond a fit's noise, and that noise does not grow with the gap.

**Targets** (:func:`slow_cluster_targets`). Each ψ cluster whose t+1 target moves it
less than ``slow_m`` beyond the ego motion, and every cluster of at most ``max_points``
points whatever its target says (one noisy fit can call a walker fast), is fitted to
each frame t+k, k = ±1 … ±K, brought into t's coordinates by the chained ego motions
(point-to-point ICP from several starts, :func:`..rigid.best_fit`). Its velocity is the
least-squares slope through the origin of the fitted displacements, d_k ≈ k·v. The
target becomes the translation v (a slow object barely turns in a sweep) when at least
``min_fits`` fits hold, they lie on that line (RMS residual at most ``max_residual_m``)
and v is slower than ``slow_m``; otherwise the t+1 target stays. A parked car the coarse
stage called dynamic gets v ≈ 0 on every side, and with it the ego flow.

**Discovery** (:func:`discover_slow_movers`). ψ holds about a third of the moving
walkers' points. The points it left static are clustered as the coarse stage clusters
ψ, and each person-sized cluster is measured the same way: one moving at walking speed
or faster along one line joins ψ as a moving cluster with that velocity as its target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..coarse.cluster import cluster_points
from ..config import Config, param
from ..geometry import transform_points
from ..rigid import best_fit, box_around, centroid_start


@dataclass(frozen=True)
class SlowTargetConfig(Config):
    """Which clusters are measured over several frames, and when the slope is believed."""

    slow_m: float = param(
        0.5, "clusters whose t+1 target moves them less than this are measured (m a sweep)",
        lo=0.0, hi=10.0,
    )  # fmt: skip
    min_fits: int = param(3, "least frames whose fit holds", lo=2, hi=64)
    max_residual_m: float = param(
        0.15, "largest RMS distance of the fitted displacements from k·v (m)", lo=0.0, hi=10.0
    )
    max_corr_m: float = param(0.3, "ICP correspondence distance (m)", lo=0.01, hi=5.0)
    iterations: int = param(30, "ICP iterations per start", lo=1, hi=1000)
    min_fitness: float = param(0.5, "least ICP fitness for a fit to hold", lo=0.0, hi=1.0)
    min_points: int = param(10, "least points of a cluster", lo=3, hi=10**6)
    max_points: int = param(
        400,
        "a cluster of more points is measured only when its t+1 target is slow; a smaller "
        "one always, since one noisy fit to t+1 can call a walker fast",
        lo=1,
        hi=10**7,
    )


@dataclass(frozen=True)
class OtherFrame:
    """Frame t+k as the fits need it: its non-ground points in frame t's coordinates and
    which of them ψ calls dynamic."""

    k: int
    points: np.ndarray  # (M, 3) in frame t's coordinates
    dynamic: np.ndarray  # (M,) bool


def to_frame_t(egos: list[np.ndarray], t: int, j: int) -> np.ndarray:
    """(4, 4) taking frame ``j``'s coordinates into frame ``t``'s; ``egos[m]`` takes frame
    m's into frame m+1's (the coarse stage's F_ego)."""
    T = np.eye(4)
    if j > t:  # t -> j is egos[j-1] ... egos[t]; we need its inverse
        for m in range(t, j):
            T = np.asarray(egos[m], np.float64) @ T
        return np.linalg.inv(T)
    for m in range(j, t):  # j -> t
        T = np.asarray(egos[m], np.float64) @ T
    return T


def other_frames(
    points: dict[int, np.ndarray],
    egos: list[np.ndarray],
    t: int,
    dynamic: dict[int, np.ndarray] | None = None,
) -> list[OtherFrame]:
    """Frames j ≠ t of ``points`` (j -> their non-ground points, frame j's coordinates) as
    the fits need them: in frame t's coordinates by the chained ``egos`` (:func:`to_frame_t`),
    with ``dynamic`` (j -> ψ of those points; None: no point is dynamic, as at
    inference)."""
    out = []
    for j, pts in sorted(points.items()):
        if j == t:
            continue
        dyn = np.zeros(len(pts), bool) if dynamic is None else dynamic[j].astype(bool)
        out.append(OtherFrame(j - t, transform_points(to_frame_t(egos, t, j), pts), dyn))
    return out


def cluster_velocity(
    src: np.ndarray, others: list[OtherFrame], v1: np.ndarray, cfg: SlowTargetConfig
) -> np.ndarray | None:
    """(3,) the velocity (m a sweep, frame t's axes) of the cluster ``src`` (K, 3) from its
    fits to ``others``, or None when too few hold or they do not lie on one line.
    ``v1``: the t+1 target's motion, the first start."""
    ks, ds = [], []
    v, resid = np.asarray(v1, np.float64), np.inf
    centre = src.mean(0)
    for o in sorted(others, key=lambda o: abs(o.k)):  # nearest frames first refine v
        near = box_around(src, o.points, 1.0 + abs(o.k) * max(float(np.linalg.norm(v)), 0.2))
        if near.sum() < cfg.min_points:
            continue
        dst = o.points[near]
        starts = [o.k * v, np.zeros(3)]
        shift = centroid_start(src, dst, o.dynamic[near], cfg.min_points)
        if shift is not None:
            starts.append(shift)
        fit = best_fit(src, dst, starts, cfg.max_corr_m, cfg.iterations, cfg.min_fitness)
        if fit is None:
            continue
        ks.append(o.k)
        ds.append(fit.apply(centre[None])[0] - centre)
        v, resid = _slope(np.array(ks, float), np.array(ds))
    if len(ks) < cfg.min_fits:
        return None
    return v if resid <= cfg.max_residual_m else None


def _slope(k: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, float]:
    """The least-squares v of d_k ≈ k·v through the origin, and the RMS residual (m)."""
    v = (k[:, None] * d).sum(0) / (k**2).sum()
    return v, float(np.sqrt(np.mean(np.sum((d - k[:, None] * v) ** 2, axis=1))))


def slow_cluster_targets(
    pc0: np.ndarray,
    ego_motion: np.ndarray,
    cluster0: np.ndarray,
    target: np.ndarray,
    has: np.ndarray,
    others: list[OtherFrame],
    cfg: SlowTargetConfig = SlowTargetConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """``target`` (N, 3) with each slow cluster's target replaced by its multi-frame
    velocity (module doc), and (N, 3) float64 that velocity on the replaced clusters'
    points (0 elsewhere). A cluster must have a target on every point (``has``) to be
    measured; ``has`` does not change."""
    target = np.array(target, np.float32)
    ego_flow = transform_points(ego_motion, pc0) - pc0
    velocity = np.zeros((len(pc0), 3))
    for c in np.unique(cluster0[cluster0 > 0]):
        sel = np.flatnonzero(cluster0 == c)
        if len(sel) < cfg.min_points or not has[sel].all():
            continue
        v1 = (target[sel] - ego_flow[sel]).mean(0)
        if np.linalg.norm(v1) >= cfg.slow_m and len(sel) > cfg.max_points:
            continue  # a fast car: its t+1 fit is good, and 8 more of them are slow
        src = pc0[sel].astype(np.float64)
        v = cluster_velocity(src, others, v1, cfg)
        if v is None or np.linalg.norm(v) >= cfg.slow_m:
            continue
        target[sel] = transform_points(ego_motion, src + v) - src
        velocity[sel] = v
    return target, velocity


@dataclass(frozen=True)
class DiscoverConfig(Config):
    """Which of the clusters ψ left static are tried as walkers, and when one is taken."""

    min_speed_m: float = param(
        0.06,
        "least speed of a discovered mover (m a sweep; 0.6 m/s at 10 Hz): a still object's "
        "fits give v within a centimetre or two of 0",
        lo=0.0,
        hi=10.0,
    )
    max_extent_m: float = param(
        1.2,
        "largest horizontal extent of a candidate (m): a person's size. A parked car seen "
        "from a moving sensor shows other faces frame by frame, and its visible centroid "
        "drifts",
        lo=0.1,
        hi=20.0,
    )
    min_height_m: float = param(
        0.6,
        "least vertical extent of a candidate (m): a branch, a wire or a kerb's edge slides "
        "along itself under ICP (on KITTI they were most of what was found), a person stands",
        lo=0.0,
        hi=10.0,
    )
    max_base_m: float = param(
        0.5,
        "a candidate's lowest point at most this far above the ground (m): people stand on "
        "it, tree crowns do not",
        lo=0.0,
        hi=10.0,
    )
    slide_aspect: float = param(
        0.0,
        "a candidate this many times longer than wide across the ground (the RMS spreads "
        "of its points) that moves along its long side is a surface sliding along itself "
        "under ICP, not a walker (0 = off, as the training targets keep it; infer "
        "--walkers uses 3: on 36 validation scenes it drops 15 of 25 false walkers and 1 "
        "of 444 true ones)",
        lo=0.0,
        hi=100.0,
    )
    slide_cos: float = param(
        0.8,
        "with slide_aspect: 'along its long side' is |cos| of the motion and that side "
        "at least this",
        lo=0.0,
        hi=1.0,
    )


def slides_along_itself(points: np.ndarray, v: np.ndarray, find: DiscoverConfig) -> bool:
    """An elongated cluster (``find.slide_aspect``) whose velocity ``v`` runs along its
    long horizontal side (``find.slide_cos``): what ICP makes of a wall or a kerb."""
    if find.slide_aspect <= 0 or len(points) < 3:
        return False
    xy = points[:, :2] - points[:, :2].mean(0)
    ev, vec = np.linalg.eigh(np.cov(xy.T))
    aspect = float(np.sqrt(ev[1] / max(ev[0], 1e-12)))
    speed = float(np.linalg.norm(v[:2]))
    along = abs(float(vec[:, 1] @ v[:2])) / speed if speed > 0 else 0.0
    return aspect > find.slide_aspect and along >= find.slide_cos


def discover_slow_movers(
    pc0: np.ndarray,
    dyn0: np.ndarray,
    cluster0: np.ndarray,
    others: list[OtherFrame],
    cluster_cfg,
    ground_z: float = 0.0,
    cfg: SlowTargetConfig = SlowTargetConfig(),
    find: DiscoverConfig = DiscoverConfig(),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points ψ left static, clustered (``cluster_cfg``, the coarse stage's
    ClusterConfig), and each person-sized cluster standing on the ground (``ground_z``,
    its height in the frame) fitted over the other frames
    (:func:`cluster_velocity`): one that moves at walking speed along one line becomes a
    moving cluster. Returns ``dyn0`` and ``cluster0`` with the discovered clusters added
    (new ids after the last) and (N, 3) float64 their velocities (0 elsewhere)."""
    dyn, clusters = dyn0.copy(), cluster0.copy()
    velocity = np.zeros((len(pc0), 3))
    still = np.flatnonzero(~dyn0 & (cluster0 == 0))
    if len(still) < cfg.min_points or not others:
        return dyn, clusters, velocity
    ids = cluster_points(pc0[still], cluster_cfg)
    next_id = int(cluster0.max()) + 1
    for c in np.unique(ids[ids > 0]):
        sel = still[ids == c]
        if not cfg.min_points <= len(sel) <= cfg.max_points:
            continue
        src = pc0[sel].astype(np.float64)
        lo, hi = src.min(0), src.max(0)
        if (hi - lo)[:2].max() > find.max_extent_m or hi[2] - lo[2] < find.min_height_m:
            continue
        if lo[2] - ground_z > find.max_base_m:
            continue
        v = cluster_velocity(src, others, np.zeros(3), cfg)
        if v is None or not find.min_speed_m <= np.linalg.norm(v[:2]) < cfg.slow_m:
            continue
        if slides_along_itself(src, v, find):
            continue
        dyn[sel], clusters[sel], velocity[sel] = True, next_id, v
        next_id += 1
    return dyn, clusters, velocity


def walking(velocity: np.ndarray, find: DiscoverConfig = DiscoverConfig()) -> np.ndarray:
    """(N,) bool: the points whose measured velocity (:func:`slow_cluster_targets`,
    :func:`discover_slow_movers`) is at least ``find.min_speed_m`` across the ground:
    the walkers, whose cluster loss ``LossConfig.slow_cluster_weight`` weighs. A parked
    object the fits measured still (v ≈ 0) is not one, nor a cluster never measured."""
    return np.linalg.norm(velocity[:, :2], axis=1) >= find.min_speed_m
