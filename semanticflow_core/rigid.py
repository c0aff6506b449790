"""One object's rigid motion onto frame t+1: Kabsch, and ICP started from several
translations.

Three stages ask the same question of a group of points of t (a ψ cluster, a predicted
instance): where does the rigid motion that best lays it onto t+1 put it? The cluster
loss's rigid targets (:mod:`.losses.rigid_targets`), the rigid refinement of a prediction
(:mod:`.model.refine`) and the ground-truth-free motion score (:mod:`.eval.motion`). One
ICP from one start slides to the nearest local fit, which for a car 1–3 m from where it
started is often the wrong one (a car's side slides along itself), so each asks ICP from
several starts and keeps the best fit: the highest fitness (the share of the object's
points with a t+1 point within ``max_corr_m``); within ``FITNESS_TIE`` of each other, the
one with an inlier RMSE lower by more than ``RMSE_TIE`` (a share), else the earlier
start. Callers put their safest start first: a wall or a hedge lays onto itself shifted
along its length as well as unshifted, and only the order keeps it still.

The usual starts (:func:`centroid_start`, :func:`moving_points1`): the shift of the
object's centroid onto the centroid of t+1's *moving* points near it (what ICP-Flow and
the rigid targets seed with), none (the object does not move beyond the ego motion), and
whatever the caller has (SeFlow's translation, the network's flow).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from .config import Config, param

_reg = o3d.pipelines.registration

#: Two fits whose fitness differs by less than this are equally good: the lower RMSE wins.
FITNESS_TIE = 0.02
#: In such a tie, a later start wins only with an RMSE lower by more than this share.
RMSE_TIE = 0.2


@dataclass(frozen=True)
class RigidSearchConfig(Config):
    """Where one object's fit onto t+1 is searched, its centroid starts, when it holds
    (what ``--refine rigid`` and the motion score share)."""

    search_m: float = param(
        3.0,
        "t+1's points this far around the object (ego-moved and where the flow put it) "
        "are its candidates (m; real cars move up to 3 m a sweep)",
        lo=0.1,
        hi=20.0,
    )
    moving_gap_m: float = param(
        0.3,
        "a point of t+1 this far from every ego-moved point of t is moving: it seeds the "
        "centroid starts (m)",
        lo=0.01,
        hi=5.0,
    )
    object_eps_m: float = param(
        0.8, "t+1's candidates within this of each other are one object (m)", lo=0.05, hi=5.0
    )
    max_corr_m: float = param(0.3, "ICP correspondence distance (m)", lo=0.01, hi=5.0)
    iterations: int = param(30, "ICP iterations per start", lo=1, hi=1000)
    min_fitness: float = param(0.5, "least ICP fitness for a fit to hold", lo=0.0, hi=1.0)
    polish: bool = param(True, "polish the best fit point-to-plane (best_fit)")


@dataclass(frozen=True)
class RigidFit:
    """The best ICP fit of one object.

    Attributes:
        transform: (4, 4) float64, taking the object's source points onto t+1.
        fitness: share of the source points with a t+1 point within ``max_corr_m``.
        rmse: RMS distance of those inliers (m).
        start: the index of the start it came from.
    """

    transform: np.ndarray
    fitness: float
    rmse: float
    start: int

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(K, 3) float64 ``points`` moved by the fit."""
        T = self.transform
        return np.asarray(points, np.float64) @ T[:3, :3].T + T[:3, 3]


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(4, 4) least-squares rigid motion taking ``src`` onto ``dst`` (both (K, 3), paired
    row by row; no reflection)."""
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cd - R @ cs
    return T


def translation(shift: np.ndarray) -> np.ndarray:
    """(4, 4) the pure translation by ``shift`` (3,)."""
    T = np.eye(4)
    T[:3, 3] = shift
    return T


def shifted(T: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """(4, 4) ``T`` followed by the translation ``shift`` (3,)."""
    out = np.array(T, np.float64)
    out[:3, 3] += shift
    return out


def box_around(points: np.ndarray, candidates: np.ndarray, margin_m: float) -> np.ndarray:
    """(M,) bool: the ``candidates`` inside the axis-aligned box of ``points`` grown by
    ``margin_m``."""
    lo, hi = points.min(0) - margin_m, points.max(0) + margin_m
    return np.all((candidates >= lo) & (candidates <= hi), axis=1)


def moving_points1(comp0: np.ndarray, pc1: np.ndarray, min_gap_m: float) -> np.ndarray:
    """(M,) bool: the points of t+1 farther than ``min_gap_m`` from every point of t moved
    by the ego motion (``comp0``): what the world's static part does not explain, so
    something that moved. For callers without the coarse stage's ψ of t+1."""
    if len(comp0) == 0:
        return np.ones(len(pc1), bool)
    d, _ = cKDTree(comp0).query(pc1, k=1, distance_upper_bound=min_gap_m)
    return ~np.isfinite(d)


def centroid_start(
    src: np.ndarray, dst: np.ndarray, moving: np.ndarray, min_points: int
) -> np.ndarray | None:
    """The shift of ``src``'s centroid onto the centroid of ``dst``'s ``moving`` points,
    or None when fewer than ``min_points`` of them move."""
    if int(moving.sum()) < min_points:
        return None
    return dst[moving].mean(0) - src.mean(0)


def best_fit(
    src: np.ndarray,
    dst: np.ndarray,
    starts: Sequence[np.ndarray],
    max_corr_m: float,
    iterations: int,
    min_fitness: float,
    polish: bool = False,
    accept: Callable[[RigidFit], bool] | None = None,
) -> RigidFit | None:
    """The best point-to-point ICP fit (module doc) of ``src`` (K, 3) onto ``dst`` (M, 3)
    over ``starts`` (each a (4, 4) transform or a (3,) translation), or None when no fit
    reaches ``min_fitness`` (and, with ``accept``, none that ``accept`` takes; the polished
    fit is checked again).

    ``polish``: the best fit is then refined point-to-plane (normals of ``dst``), at
    ``max_corr_m`` and at half of it. Point-to-point ICP between two sweeps' different
    samplings of a close car stops about 0.2 m from its true motion (the two sweeps'
    rings cross its body at other heights); point-to-plane follows the surface (0.1 m on
    the AV2 pair's close car, docs/experiments/2026-12-24-motion-score.md). It is kept
    when its fitness at ``max_corr_m`` is as good and it moves the points by less than
    ``max_corr_m`` on average: point-to-plane ICP slides freely along a plane (a wall, a
    car's flank), so it only polishes."""
    s = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(src, np.float64)))
    d = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(dst, np.float64)))
    best: RigidFit | None = None
    for k, start in enumerate(starts):
        init = np.asarray(start, np.float64)
        init = translation(init) if init.shape == (3,) else init
        res = _reg.registration_icp(
            s,
            d,
            max_corr_m,
            init,
            _reg.TransformationEstimationPointToPoint(),
            _reg.ICPConvergenceCriteria(max_iteration=iterations),
        )
        fit = RigidFit(np.asarray(res.transformation).copy(), res.fitness, res.inlier_rmse, k)
        if fit.fitness < min_fitness or (accept is not None and not accept(fit)):
            continue
        if best is None or _better(fit, best):
            best = fit
    if polish and best is not None:
        polished = _polish(s, d, best, max_corr_m, iterations)
        if accept is None or accept(polished):
            best = polished
    return best


def fit_object(
    src: np.ndarray,
    dst: np.ndarray,
    starts: Sequence[np.ndarray],
    cfg: RigidSearchConfig,
    accept: Callable[[RigidFit], bool] | None = None,
) -> RigidFit | None:
    """:func:`best_fit` with ``cfg``'s correspondence distance, iterations, fitness and
    polish."""
    return best_fit(
        src, dst, starts, cfg.max_corr_m, cfg.iterations, cfg.min_fitness, cfg.polish, accept
    )


def centroid_transforms(
    base: np.ndarray,
    comp: np.ndarray,
    dst: np.ndarray,
    moving: np.ndarray,
    cfg: RigidSearchConfig,
    min_points: int,
) -> list[np.ndarray]:
    """``base`` (the ego motion's transform of the object) followed by each shift of
    :func:`object_centroid_starts` of its ego-moved points ``comp``."""
    shifts = object_centroid_starts(comp, dst, moving, cfg.object_eps_m, min_points)
    return [shifted(base, v) for v in shifts]


def _polish(s, d, fit: RigidFit, max_corr_m: float, iterations: int) -> RigidFit:
    """``fit`` refined point-to-plane (see :func:`best_fit`), or ``fit`` when that is no
    better at ``max_corr_m``."""
    if len(d.points) < 6:
        return fit
    d.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * max_corr_m, max_nn=20))
    T = fit.transform
    for corr in (max_corr_m, max_corr_m / 2):
        T = _reg.registration_icp(
            s,
            d,
            corr,
            T,
            _reg.TransformationEstimationPointToPlane(),
            _reg.ICPConvergenceCriteria(max_iteration=iterations),
        ).transformation
    e = _reg.evaluate_registration(s, d, max_corr_m, T)
    if e.fitness < fit.fitness - FITNESS_TIE:
        return fit
    src = np.asarray(s.points)
    T = np.asarray(T)
    moved = src @ T[:3, :3].T + T[:3, 3]
    if np.linalg.norm(moved - fit.apply(src), axis=1).mean() >= max_corr_m:
        return fit
    return RigidFit(np.asarray(T).copy(), e.fitness, e.inlier_rmse, fit.start)


def _better(a: RigidFit, b: RigidFit) -> bool:
    if abs(a.fitness - b.fitness) >= FITNESS_TIE:
        return a.fitness > b.fitness
    return a.rmse < (1.0 - RMSE_TIE) * b.rmse


def object_centroid_starts(
    src: np.ndarray,
    dst: np.ndarray,
    moving: np.ndarray,
    eps_m: float,
    min_points: int,
    most: int = 3,
) -> list[np.ndarray]:
    """Shifts of ``src``'s centroid onto the centroids of the objects of ``dst`` that hold
    ``moving`` points, nearest first, at most ``most``: ``dst`` grouped by single linkage
    at ``eps_m`` (DBSCAN with one sample), a group kept when it holds at least
    ``min_points`` moving points. A point-wise test (:func:`moving_points1`) marks only
    the part of a car that left its old place, whose centroid lies ahead of the car's;
    the whole group's does not. One start per group, since the search box around an
    object often holds a neighbour too."""
    if int(moving.sum()) < min_points:
        return []
    from sklearn.cluster import DBSCAN

    groups = DBSCAN(eps=eps_m, min_samples=1).fit_predict(dst)
    counts = np.bincount(groups[moving], minlength=groups.max() + 1)
    c0 = src.mean(0)
    shifts = [dst[groups == g].mean(0) - c0 for g in np.flatnonzero(counts >= min_points)]
    return sorted(shifts, key=lambda v: float(np.linalg.norm(v)))[:most]
