"""A motion score without flow labels: does the predicted flow take each moving object
where a rigid registration of it onto t+1 puts it?

The harm scores (:mod:`.harm`) say how much flow a prediction invents on static
structure; they cannot see a car given a fraction of its motion. Real sweeps with poses
and no flow labels (a KITTI sequence, a user's own logs) still show where each object is
at t+1, so for every *object* of frame t that the coarse stage or the model calls
dynamic:

- the objects are the coarse stage's clusters (``cluster`` of the label sidecar, after
  consensus) and the predicted instances (``instance``) whose mean ``‖F − F_ego‖`` is at
  least ``min_motion_m``, unless more than ``covered_share`` of the instance's points are
  already in clusters (those are scored as the clusters); an instance's points inside
  clusters are left to them, so no point is scored twice;
- each is registered rigidly onto t+1's non-ground points around it by ICP from several
  starts (:func:`..rigid.best_fit`, as the rigid cluster targets and ``--refine rigid``
  do), in this order, which breaks ties: the shift of its ego-moved centroid onto the
  centroid of the t+1 objects nearby that ψ of t+1 calls dynamic (when the sidecar has
  it), the ego motion alone, the rigid motion closest to the prediction (so a prediction
  that is itself the best fit is not called short), no motion in the ego frame (a car
  followed at the ego's speed), and the centroid shifts onto the t+1 objects holding
  points that no ego-moved point of t explains;
  the best is then polished point-to-plane (``polish`` of :func:`..rigid.best_fit`);
- the *gap* of a point is ``‖(p + F) − T·p‖``, how far the prediction leaves it from the
  fit; a point is *left short* when its gap exceeds ``short_threshold_m``. An object
  with no fit of ``min_fitness`` is counted as unverified, never as right or wrong.

Reported: the share of the fitted objects' points left short (pooled over pairs by
summing counts), the unverified points, and every object with its fitted and predicted
motion, worst first (most points left short). Only points of t inside the evaluation box
(:class:`~.flow.EvalRegionConfig`), ground excluded, are scored.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ..config import Config, param
from ..rigid import (
    RigidSearchConfig,
    box_around,
    centroid_transforms,
    fit_object,
    kabsch,
    moving_points1,
)
from .flow import REGION_PRESETS, EvalRegionConfig, _per_point, _vec, eval_mask


@dataclass(frozen=True)
class MotionConfig(Config):
    """Which objects are scored, how each is registered, when a point is left short."""

    region: EvalRegionConfig = dataclasses.field(
        default_factory=lambda: REGION_PRESETS["opensceneflow"],
        metadata={"doc": "the evaluation box (its half extent; ground is always left out)"},
    )
    short_threshold_m: float = param(
        0.2,
        "a point is left short when the prediction leaves it farther than this from where "
        "the rigid fit puts it (m per pair)",
        lo=0.0,
        hi=10.0,
        step=0.05,
        lo_open=True,
    )
    min_motion_m: float = param(
        0.05,
        "a predicted instance is dynamic when its mean ‖F − F_ego‖ is at least this (m)",
        lo=0.0,
        hi=10.0,
        step=0.01,
    )
    covered_share: float = param(
        0.5,
        "a predicted instance with more than this share of its points in coarse clusters "
        "is scored as those clusters",
        lo=0.0,
        hi=1.0,
        step=0.05,
    )
    min_points: int = param(10, "least points of an object to score it", lo=3, hi=10**6)
    search: RigidSearchConfig = dataclasses.field(
        default_factory=RigidSearchConfig,
        metadata={"doc": "each object's fit: search, starts, acceptance (rigid.py)"},
    )


@dataclass(frozen=True)
class ObjectMotion:
    """One scored object.

    Attributes:
        source: ``"coarse"`` (a ψ cluster) or ``"model"`` (a predicted instance).
        object_id: its cluster or instance id.
        points: its scored points.
        fitness: the fit's fitness; NaN when no fit reached ``min_fitness``.
        fitted_motion_m: mean ``‖T·p − (p + F_ego)‖``, its motion beyond the ego's by the
            fit (m; NaN without a fit).
        predicted_motion_m: mean ``‖F − F_ego‖`` over its points (m).
        gap_m: mean ``‖(p + F) − T·p‖`` (m; NaN without a fit).
        short: its points with a gap above ``short_threshold_m``.
        x_m, y_m: its centroid at t (ego frame).
        pair: the pair it is in (set by :func:`pool_motion`; None in one pair's result).
    """

    source: str
    object_id: int
    points: int
    fitness: float
    fitted_motion_m: float
    predicted_motion_m: float
    gap_m: float
    short: int
    x_m: float
    y_m: float
    pair: int | None = None

    @property
    def fitted(self) -> bool:
        return not math.isnan(self.fitness)

    def describe(self) -> str:
        """One line: which object, where, its fitted and predicted motion."""
        at = "" if self.pair is None else f"pair {self.pair}, "
        head = f"{at}{self.source} {self.object_id} ({self.points} points at "
        head += f"{self.x_m:.1f}, {self.y_m:.1f} m)"
        if not self.fitted:
            return f"{head}: no rigid fit; predicted {self.predicted_motion_m:.2f} m"
        return (
            f"{head}: fit {self.fitted_motion_m:.2f} m, predicted "
            f"{self.predicted_motion_m:.2f} m, mean gap {self.gap_m:.2f} m, "
            f"{self.short} points short"
        )

    def to_dict(self) -> dict:
        out = {k: _num(v) for k, v in dataclasses.asdict(self).items() if k != "pair"}
        return out if self.pair is None else {"pair": self.pair, **out}


@dataclass(frozen=True)
class MotionScores:
    """The motion score of one pair (:func:`pair_motion`) or of many (:func:`pool_motion`).

    Attributes:
        pairs: pairs scored.
        threshold_m: ``short_threshold_m``.
        objects: every scored object, worst first (most points left short, then the
            largest mean gap).
    """

    pairs: int
    threshold_m: float
    objects: tuple[ObjectMotion, ...]

    @property
    def points(self) -> int:
        """Points of the objects with a fit."""
        return sum(o.points for o in self.objects if o.fitted)

    @property
    def short(self) -> int:
        """Of those, the points left short."""
        return sum(o.short for o in self.objects if o.fitted)

    @property
    def unverified(self) -> int:
        """Points of the objects without a fit."""
        return sum(o.points for o in self.objects if not o.fitted)

    @property
    def share_short(self) -> float:
        """``short / points``; NaN without fitted points."""
        return self.short / self.points if self.points else math.nan

    def worst(self, k: int) -> tuple[ObjectMotion, ...]:
        """The ``k`` worst objects with a fit and at least one point left short."""
        return tuple(o for o in self.objects if o.fitted and o.short)[:k]

    def to_dict(self, top: int = 20) -> dict:
        """JSON-ready: the counts, and the ``top`` worst objects."""
        return {
            "pairs": self.pairs,
            "threshold_m": self.threshold_m,
            "objects": len(self.objects),
            "points": self.points,
            "short": self.short,
            "share_short": _num(self.share_short),
            "unverified_points": self.unverified,
            "worst": [o.to_dict() for o in self.worst(top)],
        }


def _num(x):
    return None if isinstance(x, float) and math.isnan(x) else x


def _order(objects: Iterable[ObjectMotion]) -> tuple[ObjectMotion, ...]:
    def key(o: ObjectMotion):
        gap = -o.gap_m if o.fitted else math.inf
        return (-o.short, gap, -1 if o.pair is None else o.pair, o.source, o.object_id)

    return tuple(sorted(objects, key=key))


def _objects(
    keep: np.ndarray,
    residual: np.ndarray,
    cluster: np.ndarray | None,
    instance: np.ndarray | None,
    cfg: MotionConfig,
) -> list[tuple[str, int, np.ndarray]]:
    """(source, id, point indices) of the objects (module doc), over the ``keep`` points."""
    out = []
    in_cluster = np.zeros(len(keep), bool)
    if cluster is not None:
        for c in np.unique(cluster[keep & (cluster > 0)]):
            sel = np.flatnonzero(keep & (cluster == c))
            out.append(("coarse", int(c), sel))
            in_cluster[sel] = True
    if instance is not None:
        for k in np.unique(instance[keep & (instance > 0)]):
            sel = np.flatnonzero(keep & (instance == k))
            if residual[sel].mean() < cfg.min_motion_m:
                continue  # the model calls it static
            if in_cluster[sel].mean() > cfg.covered_share:
                continue
            out.append(("model", int(k), sel[~in_cluster[sel]]))
    return [o for o in out if len(o[2]) >= cfg.min_points]


def pair_motion(
    points0: np.ndarray,
    points1: np.ndarray,
    flow: np.ndarray,
    ego_flow: np.ndarray,
    ground0: np.ndarray | None,
    ground1: np.ndarray | None,
    cluster: np.ndarray | None = None,
    psi1: np.ndarray | None = None,
    instance: np.ndarray | None = None,
    cfg: MotionConfig = MotionConfig(),
) -> MotionScores:
    """The motion score of one pair's predicted ``flow`` (N, 3) (module doc).

    ``points0`` (N, 3) and ``points1`` (M, 3) are frames t and t+1, ``ego_flow`` (N, 3)
    the poses' ego flow, ``ground0`` (N,) and ``ground1`` (M,) their ground masks (None:
    no ground), ``cluster`` (N,) the coarse clusters of t (0 = none), ``psi1`` (M,) the
    coarse ψ of t+1 (non-zero = dynamic), ``instance`` (N,) the predicted instances."""
    fn = "pair_motion"
    p0 = _vec(f"{fn}: points0", points0)
    n = len(p0)
    p1 = _vec(f"{fn}: points1", points1)
    flow, ego = _vec(f"{fn}: flow", flow, n), _vec(f"{fn}: ego_flow", ego_flow, n)
    g0 = np.zeros(n, bool) if ground0 is None else _per_point(f"{fn}: ground0", ground0, n, bool)
    m = len(p1)
    g1 = np.zeros(m, bool) if ground1 is None else _per_point(f"{fn}: ground1", ground1, m, bool)
    cl = None if cluster is None else _per_point(f"{fn}: cluster", cluster, n, np.int64)
    inst = None if instance is None else _per_point(f"{fn}: instance", instance, n, np.int64)
    dyn1 = None if psi1 is None else _per_point(f"{fn}: psi1", psi1, m, bool)
    keep = eval_mask(p0, None, None, cfg.region) & ~g0
    residual = np.linalg.norm(flow - ego, axis=1)
    objects = _objects(keep, residual, cl, inst, cfg)
    if not objects:
        return MotionScores(1, cfg.short_threshold_m, ())
    src_all = p0.astype(np.float64)
    comp_all = src_all + ego
    target = p1[~g1].astype(np.float64)
    dyn_t = None if dyn1 is None else dyn1[~g1]
    gap_moving = moving_points1(comp_all[~g0], target, cfg.search.moving_gap_m)
    scored = []
    for source, oid, sel in objects:
        scored.append(_score(source, oid, sel, src_all, comp_all, flow, target, dyn_t,
                             gap_moving, residual, cfg))  # fmt: skip
    return MotionScores(1, cfg.short_threshold_m, _order(scored))


def _score(
    source: str,
    oid: int,
    sel: np.ndarray,
    src_all: np.ndarray,
    comp_all: np.ndarray,
    flow: np.ndarray,
    target: np.ndarray,
    dyn_t: np.ndarray | None,
    gap_moving: np.ndarray,
    residual: np.ndarray,
    cfg: MotionConfig,
) -> ObjectMotion:
    src, comp = src_all[sel], comp_all[sel]
    pred = src + flow[sel]
    cx, cy = (float(v) for v in src[:, :2].mean(0))
    fit = None
    sc = cfg.search
    near = box_around(np.concatenate([comp, pred]), target, sc.search_m)
    if near.sum() >= cfg.min_points:
        dst = target[near]
        ego_T = kabsch(src, comp)

        def centroid(moving):
            return centroid_transforms(ego_T, comp, dst, moving, sc, cfg.min_points)

        # Order breaks ties (:mod:`..rigid`): the coarse stage's t+1 movers first (a car
        # seen only along its flank fits as well anywhere along it), then no motion (a
        # wall does too), then the prediction, then moving with the ego (a car followed
        # at its speed), then t+1's unexplained points.
        starts = [] if dyn_t is None else centroid(dyn_t[near])
        starts += [ego_T, kabsch(src, pred), np.eye(4), *centroid(gap_moving[near])]
        fit = fit_object(src, dst, starts, sc)
    predicted = float(residual[sel].mean())
    if fit is None:
        nan = math.nan
        return ObjectMotion(source, oid, len(sel), nan, nan, predicted, nan, 0, cx, cy)
    fitted = fit.apply(src)
    gap = np.linalg.norm(pred - fitted, axis=1)
    return ObjectMotion(
        source,
        oid,
        len(sel),
        float(fit.fitness),
        float(np.linalg.norm(fitted - comp, axis=1).mean()),
        predicted,
        float(gap.mean()),
        int((gap > cfg.short_threshold_m).sum()),
        cx,
        cy,
    )


def pool_motion(
    results: Iterable[MotionScores],
    cfg: MotionConfig = MotionConfig(),
    pair_ids: Sequence[int] | None = None,
) -> MotionScores:
    """Pool per-pair results: every object kept with its pair (``pair_ids[k]`` for
    ``results[k]``, default ``k``), counts summed, worst first."""
    results = list(results)
    ids = list(range(len(results))) if pair_ids is None else list(pair_ids)
    if len(ids) != len(results):
        raise ValueError("pool_motion: one pair id per result needed")
    if any(r.threshold_m != cfg.short_threshold_m for r in results):
        raise ValueError("pool_motion: results made with another short threshold")
    objects = [dataclasses.replace(o, pair=k) for k, r in zip(ids, results, strict=True)
               for o in r.objects]  # fmt: skip
    return MotionScores(sum(r.pairs for r in results), cfg.short_threshold_m, _order(objects))
