"""What every loss returns, and the pure-torch neighbour search the losses share.

A loss is a pure function returning a :class:`LossTerm`: the scalar, and the per-point
values over frame t's points that the workbench draws as a heatmap. The scalar is always
the documented reduction of the per-point values: the mean of ``per_point`` over
``counted`` (or, for the paper's sums with a fixed normaliser such as L_Rigid's N·C, the
sum over ``counted`` divided by ``denominator``), plus, for two-sided terms (chamfer),
the mean of ``per_point1`` over ``counted1`` (frame t+1's side). :func:`reduce`
recomputes it, and tests hold every loss to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from scipy.spatial import cKDTree
from torch import Tensor


@dataclass(frozen=True)
class LossTerm:
    """A loss value and where it comes from.

    Attributes:
        value: scalar tensor (differentiable).
        per_point: (N0,) the term's value at each point of t (0 where it does not look).
        counted: (N0,) bool, the points ``value`` averages over.
        per_point1: (N1,) values at the points of t+1 for two-sided terms, else None.
        counted1: (N1,) bool, or None.
        denominator: when set, ``value`` is Σ per_point[counted] / denominator, not a mean.
    """

    value: Tensor
    per_point: Tensor
    counted: Tensor
    per_point1: Tensor | None = None
    counted1: Tensor | None = None
    denominator: float | None = None


def masked_mean(values: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``values[mask]``; 0 (keeping the graph) when the mask is empty."""
    n = mask.sum()
    return (values * mask).sum() / n.clamp(min=1)


def reduce(term: LossTerm) -> Tensor:
    """The documented reduction of a term's per-point values (tests compare it to value)."""
    if term.denominator is not None:
        out = (term.per_point * term.counted).sum() / term.denominator
    else:
        out = masked_mean(term.per_point, term.counted)
    if term.per_point1 is not None:
        assert term.counted1 is not None  # a second frame's values come with its mask
        out = out + masked_mean(term.per_point1, term.counted1)
    return out


def make_term(
    per_point: Tensor,
    counted: Tensor,
    per_point1: Tensor | None = None,
    counted1: Tensor | None = None,
    denominator: float | None = None,
) -> LossTerm:
    """A term whose value is, by construction, the documented reduction."""
    parts = (per_point, counted, per_point1, counted1, denominator)
    return LossTerm(reduce(LossTerm(per_point.new_zeros(()), *parts)), *parts)


def nearest(query: Tensor, ref: Tensor, chunk: int = 2048) -> tuple[Tensor, Tensor]:
    """Squared distance and index of each query point's nearest point of ``ref``.

    The search runs without autograd (a KD-tree on the CPU, chunked ``cdist`` on other
    devices: no compiled CUDA chamfer) and only the distances to the found neighbours are
    differentiated, so backward costs O(N), not O(N·M).
    """
    if len(ref) == 0:
        inf = query.new_full((len(query),), float("inf"))
        return inf, torch.zeros(len(query), dtype=torch.long, device=query.device)
    with torch.no_grad():
        if query.device.type == "cpu":
            tree = cKDTree(ref.detach().numpy(), balanced_tree=False)  # half the build time
            # Threads pay off only for large queries; starting them costs ~1 ms a call.
            _, i = tree.query(query.detach().numpy(), workers=-1 if len(query) > 20000 else 1)
            idx = torch.from_numpy(i).long()
        else:
            idx = nearest_index_cdist(query, ref, chunk)
    return (query - ref[idx]).square().sum(dim=1), idx


def nearest_index_cdist(query: Tensor, ref: Tensor, chunk: int = 2048) -> Tensor:
    """Index of each query point's nearest point of ``ref`` by chunked ``cdist``: the
    search :func:`nearest` runs off the CPU (it runs on a CPU too, for the tests)."""
    return torch.cat([torch.cdist(q, ref).argmin(dim=1) for q in torch.split(query, chunk)])
