"""Scores without flow labels: how much flow a prediction adds where the world is static.

A user's own logs usually have poses and no flow labels, so EPE cannot be computed. The
poses still give the ego flow F_ego = ``transform(ego_motion, pc0) - pc0`` (DESIGN.md),
which is the true flow of every static point. Most points of a street scene are static,
so the deviation ``d = ||F - F_ego||`` of a prediction F measures the *harm* it does:
flow invented on buildings, poles and parked cars. Three views, over the non-ground
points of frame t inside the evaluation box (:class:`~.flow.EvalRegionConfig`, the same
``|x|, |y| <= half_extent_m`` box as the EPE):

- **Deviation** over every such point: median, high percentile (p90) and the share above
  each of ``deviation_thresholds_m``. A few moving objects cannot move a median, so it
  measures the flow added to the static background; the shares show the tail.
- **Harm outside ψ**: among the points the coarse stage (``dufo`` of the label sidecar)
  calls static, the share with ``d > harm_threshold_m``, overall and by range and height
  band. Points ψ calls dynamic are left out, since they may move; what remains is harm
  unless ψ missed a mover, and the bands say where it happens (far sparse points, the
  ground edge, tree tops).
- **Moving instances on static points**: the predicted instances (``instance``, 0 =
  none) lying mostly on points ψ calls static: whole invented objects.

Heights are above the frame's ground height (the median z of its ground points within
``ground_radius_m``, :func:`semanticflow_core.geometry.ground_height`), so they
do not depend on where the ego origin sits. Thresholds are in metres per pair (0.1 m at
10 Hz is 1 m/s). Pooling over pairs (:func:`pool_harm`) sums counts and takes medians of
the pooled deviations, never means of per-pair figures, so big frames weigh as their
points do.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ..config import Config, param
from ..errors import InputError
from ..geometry import ground_height as _ground_height
from .flow import REGION_PRESETS, EvalRegionConfig, _per_point, _vec, eval_mask


def _increasing(name: str, edges: tuple[float, ...], positive: bool) -> None:
    if not edges:
        raise InputError(f"HarmConfig.{name}", "needs at least one value")
    if any(b <= a for a, b in zip(edges, edges[1:], strict=False)):
        raise InputError(f"HarmConfig.{name}", f"must be increasing, got {edges}")
    if positive and edges[0] <= 0:
        raise InputError(f"HarmConfig.{name}", f"must be positive, got {edges}")
    if not all(math.isfinite(e) for e in edges):
        raise InputError(f"HarmConfig.{name}", f"must be finite, got {edges}")


@dataclass(frozen=True)
class HarmConfig(Config):
    """Thresholds and bands of the harm scores (see the module docstring)."""

    region: EvalRegionConfig = dataclasses.field(
        default_factory=lambda: REGION_PRESETS["opensceneflow"],
        metadata={"doc": "the evaluation box (its half extent; ground is always left out)"},
    )
    deviation_thresholds_m: tuple[float, ...] = param(
        (0.05, 0.1, 0.2),
        "the share of points with ||F - F_ego|| above each of these is reported (m per "
        "pair); 0.05 m is the dynamic threshold at 10 Hz, 0.1 and 0.2 m the visible tail",
    )
    high_percentile: float = param(
        90.0, "the high percentile of ||F - F_ego|| reported beside the median", lo=50, hi=100
    )
    harm_threshold_m: float = param(
        0.1,
        "a point ψ calls static is harmed when ||F - F_ego|| exceeds this (m per pair; "
        "twice the dynamic threshold, so a static point's noise does not count)",
        lo=0.0,
        hi=5.0,
        step=0.01,
        lo_open=True,
    )
    range_edges_m: tuple[float, ...] = param(
        (10.0, 20.0, 35.0),
        "horizontal-range band edges (m): bands 0-10, 10-20, 20-35 and 35+ (the corners "
        "of the 70 m box); sparse far returns are where flow noise grows",
    )
    height_edges_m: tuple[float, ...] = param(
        (0.5, 1.5, 3.0),
        "height-above-ground band edges (m): below 0.5 (kerbs, the ground's edge), "
        "0.5-1.5 (car bodies), 1.5-3 (vans, people's heads) and 3+ (walls, trees, poles)",
    )
    ground_radius_m: float = param(
        20.0,
        "the ground height is the median z of the ground points within this horizontal "
        "range (m), where the ground is near flat; all ground points when none is",
        lo=0.0,
        hi=500.0,
        step=1.0,
        lo_open=True,
    )
    ground_fallback_percentile: float = param(
        5.0,
        "without ground points, the ground height is this percentile of every point's z",
        lo=0.0,
        hi=50.0,
        step=1.0,
    )
    instance_static_share: float = param(
        0.5,
        "a predicted moving instance is listed when more than this share of its points "
        "are static by ψ",
        lo=0.0,
        hi=1.0,
        step=0.05,
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        _increasing("deviation_thresholds_m", self.deviation_thresholds_m, True)
        _increasing("range_edges_m", self.range_edges_m, True)
        _increasing("height_edges_m", self.height_edges_m, False)


@dataclass(frozen=True)
class BandHarm:
    """Points ψ calls static in one band, and how many of them are harmed.

    Attributes:
        label: the band, e.g. ``"10-20 m"`` (``"all"`` for every band together).
        lo_m, hi_m: its bounds, ``[lo_m, hi_m)`` (``-inf``/``inf`` at the open ends).
        points: static-by-ψ points in it.
        harmed: of those, the ones with ``||F - F_ego|| > harm_threshold_m``.
    """

    label: str
    lo_m: float
    hi_m: float
    points: int
    harmed: int

    @property
    def share(self) -> float:
        """``harmed / points``; NaN for an empty band."""
        return self.harmed / self.points if self.points else float("nan")

    def __add__(self, other: BandHarm) -> BandHarm:
        if (self.label, self.lo_m, self.hi_m) != (other.label, other.lo_m, other.hi_m):
            raise ValueError(f"cannot pool band {self.label} with band {other.label}")
        return BandHarm(
            self.label, self.lo_m, self.hi_m, self.points + other.points, self.harmed + other.harmed
        )

    def to_dict(self) -> dict:
        share = _num(self.share)
        return {"band": self.label, "points": self.points, "harmed": self.harmed, "share": share}


@dataclass(frozen=True)
class InstanceHarm:
    """A predicted moving instance lying mostly on points ψ calls static.

    Attributes:
        instance_id: its id in the predictions (``instance``).
        points: its points among the evaluated ones.
        static_share: the share of those that ψ calls static.
        mean_deviation_m: mean ``||F - F_ego||`` over them (m): the flow it invents.
        pair: the pair it is in (set by :func:`pool_harm`; None in one pair's result).
    """

    instance_id: int
    points: int
    static_share: float
    mean_deviation_m: float
    pair: int | None = None

    def to_dict(self) -> dict:
        out = {
            "instance": self.instance_id,
            "points": self.points,
            "static_share": self.static_share,
            "mean_deviation_m": self.mean_deviation_m,
        }
        return out if self.pair is None else {"pair": self.pair, **out}


@dataclass(frozen=True)
class HarmScores:
    """The harm of one pair (:func:`pair_harm`) or of many pooled (:func:`pool_harm`).

    Attributes:
        pairs: pairs scored (1 for one pair).
        points: non-ground points of t in the box.
        median_m, high_m: median and ``high_percentile`` of ``||F - F_ego||`` (m; NaN
            without points).
        thresholds_m: ``deviation_thresholds_m``.
        above: points with ``||F - F_ego||`` above each threshold.
        psi_pairs: pairs that had ψ; the ψ-based fields pool only those.
        static: static-by-ψ points and how many are harmed; None without ψ.
        range_bands, height_bands: the same by band; None without ψ.
        instances: predicted instances lying mostly on static points, largest first;
            None without ψ or without predicted instances.
        ground_z_m: the frame's ground height (one pair; NaN when pooled).
        deviation_m: (points,) float32 ``||F - F_ego||`` of the scored points, kept for
            pooling medians.
    """

    pairs: int
    points: int
    median_m: float
    high_m: float
    thresholds_m: tuple[float, ...]
    above: tuple[int, ...]
    psi_pairs: int
    static: BandHarm | None
    range_bands: tuple[BandHarm, ...] | None
    height_bands: tuple[BandHarm, ...] | None
    instances: tuple[InstanceHarm, ...] | None
    ground_z_m: float
    deviation_m: np.ndarray = dataclasses.field(repr=False)

    def share_above(self, threshold_m: float) -> float:
        """Share of the points with ``||F - F_ego||`` above one of ``thresholds_m``."""
        if threshold_m not in self.thresholds_m:
            raise KeyError(f"{threshold_m} is not one of {self.thresholds_m}")
        n = self.above[self.thresholds_m.index(threshold_m)]
        return n / self.points if self.points else float("nan")

    @property
    def static_share(self) -> float:
        """Share of the static-by-ψ points that are harmed; NaN without ψ."""
        return self.static.share if self.static is not None else float("nan")

    def to_dict(self) -> dict:
        """JSON-ready (NaN as None; the per-point deviations left out)."""
        bands = lambda b: None if b is None else [x.to_dict() for x in b]  # noqa: E731
        return {
            "pairs": self.pairs,
            "points": self.points,
            "median_m": _num(self.median_m),
            "high_m": _num(self.high_m),
            "above": {
                f"{t:g}": {"points": n, "share": _num(self.share_above(t))}
                for t, n in zip(self.thresholds_m, self.above, strict=True)
            },
            "psi_pairs": self.psi_pairs,
            "static": None if self.static is None else self.static.to_dict(),
            "range_bands": bands(self.range_bands),
            "height_bands": bands(self.height_bands),
            "instances": bands(self.instances),
            "ground_z_m": _num(self.ground_z_m),
        }


def _num(x: float) -> float | None:
    return None if isinstance(x, float) and math.isnan(x) else x


def ground_height(points: np.ndarray, ground: np.ndarray, cfg: HarmConfig = HarmConfig()) -> float:
    """A frame's ground height (m), as the network measures heights from
    (:func:`..geometry.ground_height` with this config's radius and fallback)."""
    return _ground_height(points, ground, cfg.ground_radius_m, cfg.ground_fallback_percentile)


def _band_name(lo: float, hi: float) -> str:
    if hi == math.inf:
        return f"{lo:g}+ m"
    return f"< {hi:g} m" if lo == -math.inf else f"{lo:g}-{hi:g} m"


def _bands(edges: tuple[float, ...], first_lo: float) -> list[tuple[str, float, float]]:
    """(label, lo, hi) per band of ``edges``; the first band starts at ``first_lo``."""
    bounds = [first_lo, *edges, math.inf]
    return [(_band_name(lo, hi), lo, hi) for lo, hi in zip(bounds, bounds[1:], strict=False)]


def range_bands(cfg: HarmConfig) -> list[tuple[str, float, float]]:
    """(label, lo, hi) of the horizontal-range bands: ``0-10 m`` ... ``35+ m``."""
    return _bands(cfg.range_edges_m, 0.0)


def height_bands(cfg: HarmConfig) -> list[tuple[str, float, float]]:
    """(label, lo, hi) of the height bands: ``< 0.5 m`` ... ``3+ m``."""
    return _bands(cfg.height_edges_m, -math.inf)


def _count_bands(bands, value: np.ndarray, harmed: np.ndarray) -> tuple[BandHarm, ...]:
    out = []
    for label, lo, hi in bands:
        sel = (value >= lo) & (value < hi)
        out.append(BandHarm(label, lo, hi, int(sel.sum()), int((sel & harmed).sum())))
    return tuple(out)


def pair_harm(
    points: np.ndarray,
    flow: np.ndarray,
    ego_flow: np.ndarray,
    ground: np.ndarray | None,
    psi: np.ndarray | None = None,
    instance: np.ndarray | None = None,
    cfg: HarmConfig = HarmConfig(),
) -> HarmScores:
    """The harm of one pair's predicted ``flow`` (N, 3) against its ``ego_flow`` (N, 3).

    ``points`` (N, 3) are frame t's, ``ground`` (N,) bool its ground mask (None: no point
    is ground), ``psi`` (N,) the coarse ψ (non-zero = dynamic; None: no label sidecar),
    ``instance`` (N,) the predicted instance ids (0 = none). Scores the non-ground points
    in the box of ``cfg.region`` (see the module docstring).
    """
    fn = "pair_harm"
    p = _vec(f"{fn}: points", points)
    n = len(p)
    flow, ego = _vec(f"{fn}: flow", flow, n), _vec(f"{fn}: ego_flow", ego_flow, n)
    g = np.zeros(n, bool) if ground is None else _per_point(f"{fn}: ground", ground, n, bool)
    sel = eval_mask(p, None, None, cfg.region) & ~g
    d = np.linalg.norm(flow[sel] - ego[sel], axis=1)
    gz = ground_height(p, g, cfg)
    median, high = (
        (float(np.median(d)), float(np.percentile(d, cfg.high_percentile)))
        if d.size
        else (math.nan, math.nan)
    )
    above = tuple(int((d > t).sum()) for t in cfg.deviation_thresholds_m)
    static = rb = hb = inst = None
    if psi is not None:
        stat = _per_point(f"{fn}: psi", psi, n, bool)[sel] == 0
        harmed = d > cfg.harm_threshold_m
        ps = p[sel]
        rng = np.hypot(ps[:, 0], ps[:, 1])[stat]
        height = ps[stat, 2] - gz
        static = BandHarm("all", -math.inf, math.inf, int(stat.sum()), int((harmed & stat).sum()))
        rb = _count_bands(range_bands(cfg), rng, harmed[stat])
        hb = _count_bands(height_bands(cfg), height, harmed[stat])
        if instance is not None:
            ids = _per_point(f"{fn}: instance", instance, n, np.int64)[sel]
            inst = _static_instances(ids, stat, d, cfg)
    return HarmScores(
        pairs=1,
        points=int(sel.sum()),
        median_m=median,
        high_m=high,
        thresholds_m=cfg.deviation_thresholds_m,
        above=above,
        psi_pairs=int(psi is not None),
        static=static,
        range_bands=rb,
        height_bands=hb,
        instances=inst,
        ground_z_m=gz,
        deviation_m=d.astype(np.float32),
    )


def _static_instances(
    ids: np.ndarray, static: np.ndarray, d: np.ndarray, cfg: HarmConfig
) -> tuple[InstanceHarm, ...]:
    """Instances (id > 0) with more than ``instance_static_share`` static points, largest
    first (ties by id)."""
    fg = ids > 0
    uniq, inv, counts = np.unique(ids[fg], return_inverse=True, return_counts=True)
    n_static = np.bincount(inv, weights=static[fg].astype(np.float64), minlength=len(uniq))
    d_sum = np.bincount(inv, weights=d[fg], minlength=len(uniq))
    out = [
        InstanceHarm(int(i), int(c), float(s / c), float(ds / c))
        for i, c, s, ds in zip(uniq, counts, n_static, d_sum, strict=True)
        if s / c > cfg.instance_static_share
    ]
    return tuple(sorted(out, key=lambda r: (-r.points, r.instance_id)))


def _sum_bands(parts: list[tuple[BandHarm, ...]]) -> tuple[BandHarm, ...]:
    total = parts[0]
    for b in parts[1:]:
        total = tuple(x + y for x, y in zip(total, b, strict=True))
    return total


def pool_harm(
    results: Iterable[HarmScores],
    cfg: HarmConfig = HarmConfig(),
    pair_ids: Sequence[int] | None = None,
) -> HarmScores:
    """Pool per-pair results: counts summed, median and percentile of the pooled
    deviations. The ψ-based fields pool the pairs that had ψ (``psi_pairs`` of them);
    instances are listed largest first with their pair (``pair_ids[k]`` for
    ``results[k]``, default ``k``)."""
    results = list(results)
    ids = list(range(len(results))) if pair_ids is None else list(pair_ids)
    if len(ids) != len(results):
        raise ValueError("pool_harm: one pair id per result needed")
    if any(r.thresholds_m != cfg.deviation_thresholds_m for r in results):
        raise ValueError("pool_harm: results made with other deviation thresholds")
    d = np.concatenate([r.deviation_m for r in results]) if results else np.zeros(0, np.float32)
    with_psi = [r for r in results if r.static is not None]
    static = rb = hb = inst = None
    if with_psi:  # ψ given: the static share and both band tables are there
        static = _sum_bands([(r.static,) for r in with_psi if r.static is not None])[0]
        rb = _sum_bands([r.range_bands for r in with_psi if r.range_bands is not None])
        hb = _sum_bands([r.height_bands for r in with_psi if r.height_bands is not None])
    if any(r.instances is not None for r in results):
        inst = tuple(
            sorted(
                (
                    dataclasses.replace(x, pair=k)
                    for k, r in zip(ids, results, strict=True)
                    for x in r.instances or ()
                ),
                key=lambda x: (-x.points, x.pair, x.instance_id),
            )
        )
    return HarmScores(
        pairs=sum(r.pairs for r in results),
        points=int(d.size),
        median_m=float(np.median(d)) if d.size else math.nan,
        high_m=float(np.percentile(d, cfg.high_percentile)) if d.size else math.nan,
        thresholds_m=cfg.deviation_thresholds_m,
        above=tuple(
            sum(r.above[k] for r in results) for k in range(len(cfg.deviation_thresholds_m))
        ),
        psi_pairs=sum(r.psi_pairs for r in results),
        static=static,
        range_bands=rb,
        height_bands=hb,
        instances=inst,
        ground_z_m=math.nan,
        deviation_m=d,
    )
