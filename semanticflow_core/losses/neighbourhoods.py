"""L_SMC's neighbourhoods: they depend only on the fixed points of frame t, so they are
computed once per frame (in the training dataset's workers), never at a training step.

A KD-tree (scipy's ``cKDTree``, in C) gives both at once: the k nearest other points
(N_k) and the other points within r, nearest first, at most ``ball_k`` (B_r, PointNet++'s
capped ball query). Missing slots (a frame with fewer than k + 1 points, a sparse ball)
hold the point's own index, which adds exactly 0 to ‖m_i − m_j‖².
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch
from scipy.spatial import cKDTree
from torch import Tensor


@dataclass(frozen=True)
class Neighbourhoods:
    """knn (N, k) int64; ball (N, b) int64 with ball_ok (N, b) bool (a real neighbour)."""

    knn: np.ndarray
    ball: np.ndarray
    ball_ok: np.ndarray


def smc_neighbourhoods(points: np.ndarray, k: int, radius: float, ball_k: int) -> Neighbourhoods:
    """N_k and B_r (see the module docstring) of every point of ``points`` (N, 3)."""
    n = len(points)
    own = np.arange(n)[:, None]
    if n == 0:
        empty = np.zeros((0, k), np.int64), np.zeros((0, ball_k), np.int64)
        return Neighbourhoods(empty[0], empty[1], np.zeros((0, ball_k), bool))
    tree = cKDTree(points, balanced_tree=False)  # builds in half the time, queries as fast
    want = max(k, ball_k) + 1  # + 1: the point itself comes back first
    dist, idx = tree.query(points, k=min(want, n), workers=-1)
    dist, idx = dist.reshape(n, -1), idx.reshape(n, -1)
    # Drop each row's own entry: first, unless a duplicate point tied with it; then move
    # it to the front (False sorts first: the key is "not own").
    odd = np.flatnonzero(idx[:, 0] != own[:, 0])
    if len(odd):
        order = np.argsort(idx[odd] != own[odd], axis=1, kind="stable")
        idx[odd] = np.take_along_axis(idx[odd], order, 1)
        dist[odd] = np.take_along_axis(dist[odd], order, 1)
    idx, dist = idx[:, 1:], dist[:, 1:]
    idx = np.pad(idx, ((0, 0), (0, want - 1 - idx.shape[1])), constant_values=-1)
    dist = np.pad(dist, ((0, 0), (0, want - 1 - dist.shape[1])), constant_values=np.inf)
    real = idx >= 0
    idx = np.where(real, idx, own)
    knn = idx[:, :k]
    ball_ok = real[:, :ball_k] & (dist[:, :ball_k] <= radius)
    ball = np.where(ball_ok, idx[:, :ball_k], own)
    return Neighbourhoods(knn.astype(np.int64), ball.astype(np.int64), ball_ok)


@dataclass(frozen=True)
class SmcGraph:
    """L_SMC's weighted neighbour graph as fixed-width rows: point i's neighbours
    ``cols[i]`` (N, K) with weights ``weights[i]`` (w_KNN per KNN edge, w_BallQ per real
    ball edge, 0 for padding). ``W`` is the same as an (N, N) CSR matrix."""

    cols: np.ndarray
    weights: np.ndarray

    @functools.cached_property
    def W(self) -> sp.csr_matrix:
        # Every row has K entries: the CSR arrays are the (N, K) arrays themselves (a
        # repeated column is summed by the product, as it should be).
        n, k = self.cols.shape
        indptr = np.arange(0, n * k + 1, k)
        return sp.csr_matrix((self.weights.ravel(), self.cols.ravel(), indptr), shape=(n, n))

    @property
    def degree(self) -> np.ndarray:
        """(N,) Σ_j w_ij."""
        return self.weights.sum(axis=1)

    def matmul(self, x: Tensor) -> Tensor:
        """W @ x for x (N, D), differentiable in x: scipy's CSR product on a CPU (an
        order of magnitude faster than torch's there), torch's sparse CSR elsewhere."""
        if x.device.type == "cpu":
            return _ScipyMatmul.apply(x, self)
        return self.torch_matmul(x)

    def torch_matmul(self, x: Tensor) -> Tensor:
        """W @ x by torch's sparse CSR product on x's device (what :meth:`matmul` runs
        off the CPU; it runs on a CPU too, for the tests)."""
        W = self.W
        W = torch.sparse_csr_tensor(
            torch.from_numpy(W.indptr).long(),
            torch.from_numpy(W.indices).long(),
            torch.from_numpy(W.data),
            W.shape,
            device=x.device,
        )
        return W @ x


class _ScipyMatmul(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: Tensor, graph: SmcGraph) -> Tensor:
        ctx.graph = graph
        return torch.from_numpy(np.asarray(graph.W @ x.detach().numpy(), np.float32))

    @staticmethod
    def backward(ctx, grad: Tensor):
        out = ctx.graph.W.T @ grad.contiguous().numpy()  # CSC view: no conversion
        return torch.from_numpy(np.asarray(out, np.float32)), None


def smc_graph(nb: Neighbourhoods, w_knn: float, w_ball: float) -> SmcGraph:
    """The weighted graph of :class:`Neighbourhoods` (self entries add exactly 0 to L_SMC,
    so padding slots keep their weight harmlessly; unreal ball slots get weight 0)."""
    cols = np.concatenate([nb.knn, nb.ball], axis=1).astype(np.int32)
    w = np.concatenate(
        [np.full(nb.knn.shape, w_knn, np.float32), np.where(nb.ball_ok, w_ball, 0.0)], axis=1
    )
    return SmcGraph(cols, w.astype(np.float32))
