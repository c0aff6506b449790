"""Class-agnostic instance segmentation baselines on the non-ground points of frame t.

* DBSCAN (scikit-learn's algorithm, label for label, in `coarse/cluster.py`; on 0.1 m voxel
  centres weighted by counts, as the coarse stage).
* Ward linkage (scikit-learn ``AgglomerativeClustering``) with a k-nearest-neighbour
  connectivity graph (without it Ward needs an N × N matrix) on 0.3 m voxel centres, cut
  at ``distance_threshold``. Ward's merge distance grows with the clusters' sizes
  (√(2·nₐ·n_b / (nₐ + n_b)) × the centroid distance), so the threshold is not metres:
  40 keeps a car's voxels together and apart from a wall 7 m away.
* The coarse pseudo-labels' clusters (read from a label file by the harness).

Labels are (N,) int, 0 for ground and noise.
"""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.cluster import AgglomerativeClustering
from sklearn.neighbors import kneighbors_graph

from ..coarse.cluster import relabel, voxel_centres, voxel_dbscan


def dbscan_instances(
    points: np.ndarray,
    ground: np.ndarray,
    eps: float = 0.8,
    min_samples: int = 5,
    min_points: int = 10,
) -> np.ndarray:
    out = np.zeros(len(points), np.int32)
    ng = ~ground
    if ng.sum() >= min_samples:
        out[ng] = relabel(voxel_dbscan(points[ng], eps, min_samples, 0.1) + 1, min_points)
    return out


def ward_instances(
    points: np.ndarray,
    ground: np.ndarray,
    distance_threshold: float = 40.0,
    voxel: float = 0.3,
    neighbours: int = 10,
    min_points: int = 10,
) -> np.ndarray:
    out = np.zeros(len(points), np.int32)
    ng = np.flatnonzero(~ground)
    if len(ng) < neighbours + 1:
        return out
    centres, inverse, _ = voxel_centres(points[ng], voxel)
    k = min(neighbours, len(centres) - 1)
    graph = kneighbors_graph(centres, k, include_self=False)
    ward = AgglomerativeClustering(
        n_clusters=None, distance_threshold=distance_threshold, linkage="ward", connectivity=graph
    )
    with warnings.catch_warnings():
        # A street's k-NN graph is never one component; scikit-learn then joins the parts
        # itself, which is what the baseline wants, and says so once per frame.
        warnings.filterwarnings("ignore", "the number of connected components", UserWarning)
        ward.fit(centres)
    out[ng] = relabel(ward.labels_[inverse] + 1, min_points)
    return out
