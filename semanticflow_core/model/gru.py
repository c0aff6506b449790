"""``nn.GRUCell``'s function with its input projection given and a hand-written backward.

The network's GRU_p reads its voxel's state h_v[vox]: the input projection
W_ih·h_v[vox] + b_ih equals (W_ih·h_v + b_ih)[vox], so it is computed on the ~7k voxels
and gathered, not on the ~25k points. :func:`gru_cell` then applies the cell's gates
(PyTorch's order r, z, n; the cell's own weights, so checkpoints load unchanged):

    r = σ(gi_r + gh_r),  z = σ(gi_z + gh_z),  n = tanh(gi_n + r ⊙ gh_n),
    h' = (1 − z) ⊙ n + z ⊙ h,     gi = x W_ihᵀ + b_ih,  gh = h W_hhᵀ + b_hh,

with one autograd node for the element-wise part, whose backward writes the gates'
gradients into one (N, 3H) buffer: autograd's own graph of ``torch.gru_cell`` on a CPU is
a dozen nodes and a concatenation of the three gates' gradients per call.
tests/core/model/test_speedups.py holds both to ``nn.GRUCell``, gradients included.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F


def gru_cell(cell: nn.GRUCell, gi: Tensor, h: Tensor) -> Tensor:
    """``cell(x, h)`` given ``gi = F.linear(x, cell.weight_ih, cell.bias_ih)`` (N, 3H)."""
    gh = F.linear(h, cell.weight_hh, cell.bias_hh)
    return _GRUGates.apply(gi, gh, h)


def input_gates(cell: nn.GRUCell, x: Tensor) -> Tensor:
    return F.linear(x, cell.weight_ih, cell.bias_ih)


class _GRUGates(torch.autograd.Function):
    @staticmethod
    def forward(ctx, gi: Tensor, gh: Tensor, h: Tensor) -> Tensor:
        k = h.shape[1]
        rz = torch.sigmoid_(gi[:, : 2 * k] + gh[:, : 2 * k])
        r, z = rz[:, :k], rz[:, k:]
        ghn = gh[:, 2 * k :]
        n = torch.tanh_(torch.addcmul(gi[:, 2 * k :], r, ghn))
        out = torch.addcmul(n, z, h - n)
        ctx.save_for_backward(rz, n, ghn, h)
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, g: Tensor):
        rz, n, ghn, h = ctx.saved_tensors
        k = h.shape[1]
        r, z = rz[:, :k], rz[:, k:]
        dgi = g.new_empty((len(h), 3 * k))
        dn = torch.mul(g, 1 - z, out=dgi[:, 2 * k :])
        dn.mul_(1 - n * n)  # through tanh
        torch.mul(dn, ghn, out=dgi[:, :k]).mul_(r * (1 - r))  # r's pre-activation
        torch.mul(g, h - n, out=dgi[:, k : 2 * k]).mul_(z * (1 - z))  # z's
        dgh = dgi.clone()
        dgh[:, 2 * k :].mul_(r)
        return dgi, dgh, g * z
