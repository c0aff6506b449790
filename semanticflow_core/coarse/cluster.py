"""Instance clusters of the dynamic points and their temporal consensus (eq. 3).

Clustering: DBSCAN (default; scikit-learn's algorithm, label for label, in
:func:`dbscan`) or scikit-learn's HDBSCAN on the dynamic non-ground points; clusters
under ``min_cluster_points`` are dropped. Ids are ints, 0 = none, numbered per frame.

Consensus, as realised here: the clusters of t−1 and t+1 are brought into t's
coordinates with the ego motion. A cluster C of t *matches* the cluster of a neighbour
frame whose centroid is nearest, if nearer than ``match_shift_m`` (an object moves less
than that in one frame). The matched cluster is moved by the centroid shift (removing
the object's own motion), and a point of C is *supported* when a point of it lies within
``support_m``. C keeps its points supported by t−1 or t+1; a cluster matched in neither
is dropped. With no neighbour frame at all (a one-frame scene) clusters are kept.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from sklearn.cluster import HDBSCAN

from .config import ClusterConfig


def voxel_centres(points: np.ndarray, voxel: float):
    """Mean point of each occupied voxel: (centres (V, 3), inverse (N,), counts (V,))."""
    ijk = np.floor(points / voxel).astype(np.int64)
    ijk -= ijk.min(axis=0)
    span = ijk.max(axis=0) + 1
    key = (ijk[:, 0] * span[1] + ijk[:, 1]) * span[2] + ijk[:, 2]  # one int per voxel: a
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)  # 1-D sort
    inverse = inverse.ravel()
    v = len(counts)  # bincount sums in point order, as np.add.at did, at 25x the speed
    centres = np.stack([np.bincount(inverse, points[:, k], v) for k in range(3)], axis=1)
    return centres / counts[:, None], inverse, counts


def dbscan(points: np.ndarray, eps: float, min_samples: int, weight=None) -> np.ndarray:
    """(N,) DBSCAN labels (−1 = noise), equal to scikit-learn's ``DBSCAN.fit_predict``.

    scikit-learn weighs each sample's neighbours with one ``np.sum`` per sample in a
    Python loop and keeps every neighbour list as an object array: half of an AV2
    frame's vote. Here the neighbour pairs come from one KD-tree call, the weighted
    counts from one ``bincount``, and the clusters from the connected components of the
    core points. scikit-learn's numbering and border rule are kept: clusters are
    numbered in order of their lowest-index core point, and its depth-first search
    finishes each cluster before it starts the next, so a border point within ``eps`` of
    several clusters takes the lowest-numbered one.
    """
    n = len(points)
    w = np.ones(n) if weight is None else np.asarray(weight, np.float64)
    pairs = cKDTree(points).query_pairs(eps, output_type="ndarray")  # i < j, d ≤ eps
    i, j = pairs[:, 0], pairs[:, 1]  # (0, 2) when there are none
    count = w + np.bincount(i, w[j], n) + np.bincount(j, w[i], n)  # a sample counts itself
    core = count >= min_samples
    labels = np.full(n, -1, np.int64)
    if not core.any():
        return labels
    both = core[i] & core[j]
    graph = csr_matrix((np.ones(both.sum(), np.int8), (i[both], j[both])), shape=(n, n))
    # Weak components of the one-way graph: the undirected ones without symmetrising.
    _, comp = connected_components(graph, directed=True, connection="weak")
    core_idx = np.flatnonzero(core)
    ids, first = np.unique(comp[core_idx], return_index=True)
    rank = np.empty(comp.max() + 1, np.int64)
    rank[ids[np.argsort(first)]] = np.arange(len(ids))
    labels[core_idx] = rank[comp[core_idx]]
    # Border points: non-core with a core neighbour take the lowest neighbouring label.
    a = np.concatenate([i, j])
    b = np.concatenate([j, i])
    edge = ~core[a] & core[b]
    border = np.full(n, np.iinfo(np.int64).max)
    np.minimum.at(border, a[edge], labels[b[edge]])
    reached = border < np.iinfo(np.int64).max
    labels[reached] = border[reached]
    return labels


def voxel_dbscan(points: np.ndarray, eps: float, min_samples: int, voxel: float) -> np.ndarray:
    """(N,) DBSCAN labels (−1 = noise) of ``points``, computed on voxel centres.

    Each occupied voxel becomes one sample at its points' mean, weighted by its point
    count, so DBSCAN's core-point rule (weighted neighbours ≥ ``min_samples``) is kept
    while dense LiDAR surfaces stop producing thousands of neighbours per point.
    """
    if voxel <= 0:
        return dbscan(points, eps, min_samples)
    centres, inverse, counts = voxel_centres(points, voxel)
    return dbscan(centres, eps, min_samples, counts)[inverse]


def cluster_points(points: np.ndarray, cfg: ClusterConfig) -> np.ndarray:
    """(N,) int32 cluster ids of ``points`` (0 = noise or too small), numbered from 1."""
    if len(points) < max(cfg.min_samples, 2):
        return np.zeros(len(points), np.int32)
    points = points * np.array([1.0, 1.0, cfg.z_scale])
    if cfg.method == "hdbscan":
        raw = HDBSCAN(
            min_cluster_size=max(cfg.min_cluster_points, 2), min_samples=cfg.min_samples
        ).fit_predict(points)
    else:
        raw = voxel_dbscan(points, cfg.eps_m, cfg.min_samples, cfg.voxel_m)
    return relabel(raw + 1, cfg.min_cluster_points)


def relabel(labels: np.ndarray, min_points: int = 1) -> np.ndarray:
    """Renumber ids 1..K in order of first appearance, dropping those under ``min_points``."""
    out = np.zeros(len(labels), np.int32)
    ids, first, counts = np.unique(labels, return_index=True, return_counts=True)
    keep = (ids > 0) & (counts >= min_points)
    order = np.argsort(first[keep])
    new = np.zeros(ids.max() + 1 if len(ids) else 1, np.int32)
    new[ids[keep][order]] = np.arange(1, keep.sum() + 1)
    out[:] = new[labels]
    return out


def _centroids(points: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ids = np.unique(labels[labels > 0])
    return ids, np.stack([points[labels == i].mean(0) for i in ids]) if len(ids) else np.zeros(
        (0, 3)
    )


def consensus(
    points: np.ndarray,
    labels: np.ndarray,
    neighbours: list[tuple[np.ndarray, np.ndarray]],
    cfg: ClusterConfig,
    min_points: int = 1,
) -> np.ndarray:
    """Refine the clusters ``labels`` of ``points`` (frame t) by temporal consensus.

    ``neighbours`` holds (points in t's coordinates, cluster ids) of t−1 and/or t+1.
    """
    if not neighbours:
        return labels.copy()
    ids, cents = _centroids(points, labels)
    supported = np.zeros(len(points), dtype=bool)
    matched = np.zeros(len(ids), dtype=bool)
    for n_pts, n_lab in neighbours:
        n_ids, n_cents = _centroids(n_pts, n_lab)
        if len(n_ids) == 0:
            continue
        for k, (cid, c) in enumerate(zip(ids, cents, strict=True)):
            d = np.linalg.norm(n_cents - c, axis=1)
            j = int(np.argmin(d))
            if d[j] > cfg.match_shift_m:
                continue
            matched[k] = True
            member = np.flatnonzero(labels == cid)
            other = n_pts[n_lab == n_ids[j]] + (c - n_cents[j])
            dist, _ = cKDTree(other).query(points[member], distance_upper_bound=cfg.support_m)
            supported[member[np.isfinite(dist)]] = True
    out = np.where(supported, labels, 0)
    out[np.isin(labels, ids[~matched])] = 0
    return relabel(out, min_points)
