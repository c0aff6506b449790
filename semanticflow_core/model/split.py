"""Cutting an instance where frame t+1 shows part of it standing still (beyond the paper).

The network's flow and foreground are smooth: a parked car beside a passing one gets much
of the mover's flow and foreground, and so do unremoved ground returns between a
motorcyclist and the car parked beside it, so the grouping of :mod:`.instances` (cubes
linked within 2 m whose flows agree) chains mover and neighbour into one instance (KITTI
frame 1: a motorcyclist and a parked car in one 281-point instance;
docs/experiments/2026-12-24-split.md). The flow cannot tell them apart; frame t+1 can.
For each ``cell_m`` cube of an instance, the median distance from its points to t+1's
nearest points is measured moved by the predicted flow (d_F) and by the ego flow (d_ego):

* moving evidence: d_ego − d_F ≥ ``split_margin_m`` (a mover's ends);
* static evidence: d_F − d_ego ≥ ``split_margin_m`` for the predicted motion and for
  that motion turned by ±12.5° and ±25°: standing still explains t+1 and no motion near
  the prediction does (a parked car's end faces). The turns matter: the network's
  heading errs by 15° on a turning car, and on a long side, which slides along itself,
  that error alone makes d_F larger than d_ego;
* undecided otherwise: a surface that slides along itself looks alike under both.

Evidence cubes of one kind, linked as the instance's are, make a seed when they hold at
least ``split_min_points`` points (a few noisy cubes on a wheel or a sill make none). An
instance with a moving seed and static seeds holding at least ``split_min_share`` of its
points is cut: each other cube goes with the seed nearest along a path of cubes linked
within ``split_link_m`` (over the object's surface, not across the gap between two
objects; cubes no seed reaches stay), and the static side leaves the foreground, since it
is not a moving instance; what stays is grouped again. With ``split_still`` (the default)
an instance with static seeds and no moving one is cut the same way, every cube its
static seeds reach leaving the foreground, and the static seeds are grouped across
instances: the far end of a parked car that the network gave less of the mover's motion
is an instance of its own, whose 33 points of static evidence make no seed alone
(``split_min_points`` 45) but do with the rest of that car's (the passing-car scene of
``tests/core/model/test_split.py``). Without it, such an instance is left whole for the
gate (:mod:`.gate`) to judge.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from ..grouping import cells_of, group_instances


def _cube_median(values: np.ndarray, cube: np.ndarray, n: int) -> np.ndarray:
    """(n,) the median (upper, for even counts) of ``values`` in each cube."""
    order = np.lexsort((values, cube))
    counts = np.bincount(cube, minlength=n)
    start = np.cumsum(counts) - counts
    return values[order][start + counts // 2]


def static_cut(
    points: np.ndarray,
    flow: np.ndarray,
    ego_flow: np.ndarray,
    pc1: np.ndarray,
    instance: np.ndarray,
    cfg,
) -> np.ndarray:
    """(N,) bool: the points of ``instance`` (ids > 0) that t+1 (``pc1``, the points the
    network saw) shows standing still beside a part that moves (module docstring). ``cfg``
    is an :class:`~.instances.InstanceConfig`."""
    cut = np.zeros(len(points), bool)
    on = np.flatnonzero(instance > 0)
    if not len(on) or not len(pc1):
        return cut
    tree = cKDTree(pc1)
    d_e = tree.query(points[on] + ego_flow[on])[0]
    # Cubes of one instance only: a cube never holds two instances' points.
    cube = np.unique(
        np.stack([instance[on], cells_of(points[on], cfg.cell_m)], 1), axis=0, return_inverse=True
    )[1].reshape(-1)
    n = int(cube.max()) + 1
    still = _cube_median(d_e, cube, n)
    size = np.bincount(cube, minlength=n).astype(np.float64)[:, None]
    centre = np.stack([np.bincount(cube, points[on, j], n) for j in range(3)], 1) / size
    seed = _seeds(points, on, cube, _cube_median(tree.query(points[on] + flow[on])[0], cube, n)
                  - still, cfg)  # fmt: skip
    owner = np.zeros(n, np.int64)
    owner[cube] = instance[on]
    size_of = np.bincount(cube, minlength=n)
    strict_all = None
    if cfg.split_still and (seed == -1).any():  # static seeds grouped across instances
        near = _nearest_turned(points[on], flow[on], ego_flow[on], tree)
        strict_all = _seeds(points, on, cube, _cube_median(near, cube, n) - still, cfg)
    for k in np.unique(instance[on]):
        mine = np.flatnonzero(owner == k)
        if not (seed[mine] == -1).any():
            continue
        if not (seed[mine] == 1).any() and not cfg.split_still:
            continue
        robust = np.where(seed == -1, 0, seed)
        if strict_all is not None:
            strict = strict_all
        else:
            rows = np.flatnonzero(np.isin(cube, mine))
            near = _nearest_turned(points[on[rows]], flow[on[rows]], ego_flow[on[rows]], tree)
            d_near = np.zeros(len(on))
            d_near[rows] = near
            strict = _seeds(points, on, cube, _cube_median(d_near, cube, n) - still, cfg, mine)
        robust[strict == -1] = -1
        if size_of[mine[robust[mine] == -1]].sum() < cfg.split_min_share * size_of[mine].sum():
            continue  # a few low cubes of a long car, not a car parked beside it
        side = _nearest_seed(centre[mine], robust[mine], cfg.split_link_m)
        cut[on[np.isin(cube, mine[side == -1])]] = True
    return cut


#: The turns of the predicted motion a static seed must hold against (module docstring).
TURNS_DEG = (-25.0, -12.5, 0.0, 12.5, 25.0)


def _nearest_turned(
    points: np.ndarray, flow: np.ndarray, ego_flow: np.ndarray, tree: cKDTree
) -> np.ndarray:
    """(n,) per point, the least distance to t+1 over the predicted motion beyond the
    ego's turned about z by each of :data:`TURNS_DEG`."""
    residual = (flow - ego_flow).astype(np.float64)
    out = np.full(len(points), np.inf)
    for turn in np.radians(TURNS_DEG):
        c, s = np.cos(turn), np.sin(turn)
        turned = np.c_[c * residual[:, 0] - s * residual[:, 1],
                       s * residual[:, 0] + c * residual[:, 1], residual[:, 2]]  # fmt: skip
        out = np.minimum(out, tree.query(points + ego_flow + turned)[0])
    return out


def _seeds(
    points: np.ndarray,
    on: np.ndarray,
    cube: np.ndarray,
    gap: np.ndarray,
    cfg,
    only: np.ndarray | None = None,
) -> np.ndarray:
    """(n,) int8 per cube: −1 in a static seed, +1 in a moving seed, 0 elsewhere, from
    each cube's ``gap`` (median distance to t+1 when moved minus that when still); only
    the cubes ``only`` when given."""
    n = len(gap)
    evidence = np.where(gap >= cfg.split_margin_m, -1, np.where(-gap >= cfg.split_margin_m, 1, 0))
    if only is not None:
        keep = np.zeros(n, bool)
        keep[only] = True
        evidence[~keep] = 0
    seed = np.zeros(n, np.int8)
    for kind in (-1, 1):
        mask = np.zeros(len(points), bool)
        mask[on[evidence[cube] == kind]] = True
        grouped = group_instances(
            points, points, mask, cfg.link_m, np.inf, cfg.split_min_points, cfg.cell_m,
            cfg.link_per_m, cfg.link_min_m,
        )  # fmt: skip
        seed[cube[grouped[on] > 0]] = kind
    return seed


def _nearest_seed(centre: np.ndarray, seed: np.ndarray, link_m: float) -> np.ndarray:
    """(n,) each cube's side: that of the seed cube nearest along cubes linked within
    ``link_m`` (0 for cubes no seed reaches: they stay as they are). The path runs over the
    object's surface, so the long side of a parked car that slides along itself goes with
    that car's ends, not with the mover 0.7 m across the gap."""
    pairs = cKDTree(centre).query_pairs(link_m, output_type="ndarray")
    d = np.linalg.norm(centre[pairs[:, 0]] - centre[pairs[:, 1]], axis=1) + 1e-9
    graph = coo_matrix((d, (pairs[:, 0], pairs[:, 1])), shape=(len(centre),) * 2).tocsr()
    seeds = np.flatnonzero(seed != 0)
    _, _, source = dijkstra(
        graph, directed=False, indices=seeds, return_predecessors=True, min_only=True
    )
    side = np.zeros(len(centre), np.int8)
    reached = source >= 0
    side[reached] = seed[source[reached]]
    return side
