"""Voxel and pillar indexing and scatter operations, in pure torch (any device)."""

from __future__ import annotations

import torch
from torch import Tensor


def scatter_mean(values: Tensor, index: Tensor, size: int, count: Tensor | None = None) -> Tensor:
    """Mean of ``values`` (N, D) per ``index`` (N,) into (size, D); empty slots are 0.
    ``count``: the points per slot, when known (the GRU loop's voxels, every iteration)."""
    out = values.new_zeros((size, values.shape[1])).index_add(0, index, values)
    if count is None:
        count = values.new_zeros(size).index_add(0, index, values.new_ones(len(index)))
    return out / count.clamp(min=1)[:, None]


def voxel_ids(points: Tensor, batch: Tensor, voxel: float) -> tuple[Tensor, int]:
    """Eq. 2: v = ⌊p / Δ⌋ per point, made unique per sample. Returns (N,) ids in
    0..V−1 and V."""
    if len(points) == 0:
        return torch.zeros(0, dtype=torch.long, device=points.device), 0
    ijk = torch.floor(points / voxel).long()
    ijk = ijk - ijk.min(dim=0).values  # >= 0
    span = ijk.max(dim=0).values + 1
    # One int64 key per point (batch, i, j, k in mixed radix): a 1-D unique is a sort,
    # where unique(dim=0) compares rows one by one (160 ms for 30k points).
    key = ((batch * span[0] + ijk[:, 0]) * span[1] + ijk[:, 1]) * span[2] + ijk[:, 2]
    _, inverse = torch.unique(key, return_inverse=True)
    return inverse, int(inverse.max()) + 1


def pillar_index(
    points: Tensor, batch: Tensor, voxel: float, range_m: float, grid: int
) -> tuple[Tensor, Tensor]:
    """Flat BEV cell index ``b·G² + iy·G + ix`` per point (points outside the grid are
    clamped to its border) and the points' offsets from their cell centres (N, 2)."""
    ij = torch.floor((points[:, :2] + range_m) / voxel).long().clamp(0, grid - 1)
    centre = (ij.to(points.dtype) + 0.5) * voxel - range_m
    flat = batch * grid * grid + ij[:, 1] * grid + ij[:, 0]
    return flat, points[:, :2] - centre


def gather_rows(values: Tensor, index: Tensor) -> Tensor:
    """``values[index]`` (rows), whose backward is one ``index_add_``: autograd's own
    (an ``index_put_`` with accumulation, or ``index_select``'s) runs, under
    ``torch.use_deterministic_algorithms`` as training sets it, a path that expands the
    index to every element and sorts or scatters it (~8 ms a call for 25k × 96 on a CPU,
    against 3). The sum over the rows gathered from one is accumulated in index order
    either way."""
    return _GatherRows.apply(values, index)


class _GatherRows(torch.autograd.Function):
    @staticmethod
    def forward(ctx, values: Tensor, index: Tensor) -> Tensor:
        ctx.save_for_backward(index)
        ctx.rows = values.shape[0]
        return values.index_select(0, index)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: Tensor):
        (index,) = ctx.saved_tensors
        out = grad.new_zeros((ctx.rows, *grad.shape[1:]))
        return out.index_add_(0, index, grad), None
