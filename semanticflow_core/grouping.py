"""Grouping points into instances by distance and flow: the one grouping that inference
(:mod:`.model.instances`) and L_Rigid's masks (:mod:`.losses.terms`) share."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


def cells_of(points: np.ndarray, cell_m: float) -> np.ndarray:
    """(N,) int64: each point's ``cell_m`` cube, numbered 0.. in the cubes' sorted order."""
    k = np.floor(points / cell_m).astype(np.int64) + (1 << 20)  # 21 bits an axis
    key = (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]
    return np.unique(key, return_inverse=True)[1].reshape(-1)


def group_instances(
    points: np.ndarray,
    flow: np.ndarray,
    foreground: np.ndarray,
    link_m: float,
    max_flow_diff_m: float,
    min_points: int,
    cell_m: float = 0.5,
    link_per_m: float = 0.0,
    link_min_m: float = 0.0,
) -> np.ndarray:
    """(N,) int32 ids (0 = none, 1.. in order of each instance's first point): connected
    components of the ``foreground`` points, gathered into ``cell_m`` cubes first (a
    cube's points stay together); two cubes are linked when their centroids are within
    ``link_m`` and their mean flows differ by less than ``max_flow_diff_m``. Components
    under ``min_points`` points are dropped. The cubes keep the neighbour search small:
    half of a frame's points within 2 m of each other are millions of point pairs.

    With ``link_per_m`` > 0 the link grows with range: two cubes whose centres lie ``r`` m
    from the sensor on average (horizontally) link within ``clip(link_per_m · r,
    link_min_m, link_m)``. A LiDAR's rings part with range, so a far object needs the long
    link to hold together, while near objects, densely sampled, need less, and a short
    link keeps apart neighbours that move alike (a cyclist beside a car, a convoy)."""
    out = np.zeros(len(points), np.int32)
    idx = np.flatnonzero(foreground)
    if len(idx) < min_points:
        return out
    cell = cells_of(points[idx], cell_m)
    n_cell = int(cell.max()) + 1
    size = np.bincount(cell, minlength=n_cell).astype(np.float64)[:, None]
    centre = np.stack([np.bincount(cell, points[idx, j], n_cell) for j in range(3)], 1) / size
    mean_flow = np.stack([np.bincount(cell, flow[idx, j], n_cell) for j in range(3)], 1) / size
    pairs = cKDTree(centre).query_pairs(link_m, output_type="ndarray")
    if link_per_m > 0 and len(pairs):
        r = np.hypot(centre[:, 0], centre[:, 1])
        limit = np.clip(link_per_m * 0.5 * (r[pairs[:, 0]] + r[pairs[:, 1]]), link_min_m, link_m)
        pairs = pairs[np.linalg.norm(centre[pairs[:, 0]] - centre[pairs[:, 1]], axis=1) < limit]
    diff = np.linalg.norm(mean_flow[pairs[:, 0]] - mean_flow[pairs[:, 1]], axis=1)
    pairs = pairs[diff < max_flow_diff_m]
    graph = coo_matrix(
        (np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n_cell, n_cell)
    )
    comp = connected_components(graph, directed=False)[1][cell]
    _, first, inverse, counts = np.unique(
        comp, return_index=True, return_inverse=True, return_counts=True
    )
    keep = counts >= min_points
    # Number the kept components by their first point, so ids do not depend on scipy's order.
    order = np.argsort(first[keep])
    ids = np.zeros(len(counts), np.int32)
    ids[np.flatnonzero(keep)[order]] = np.arange(1, keep.sum() + 1, dtype=np.int32)
    out[idx] = ids[inverse]
    return out
