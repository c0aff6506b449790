"""A local cost volume between the two frames' BEV pillar maps (beyond the paper).

Stacking the two frames' pillar features along the channels (DeFlow's way, and the
paper's) leaves the U-Net to discover displacement from channel pairs; measured, the
``tiny`` network then regresses large displacements toward typical ones (docs/model.md,
"Can it learn?"). A cost volume states the match directly, as in PWC-Net and RAFT: for
each cell x of t (already ego-compensated into t+1's coordinates) and each displacement
d in a (2r+1)² window, corr(x, d) = ⟨φ(B₀)(x), φ(B₁)(x + d)⟩ / √c, with φ a small
convolution shared by both frames. It is computed on a map pooled by ``stride`` (0.6 m
cells for ``tiny``, so r = 4 reaches ±2.4 m: 24 m/s at 10 Hz), and alongside it the
soft-argmax displacement Σ_d softmax(corr)_d · d, in window units, as two more channels.
The encoder takes both at its first stride-2 level.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from .encoder import conv_block


class LocalCorrelation(nn.Module):
    offsets: Tensor  # a buffer (register_buffer below), not a submodule

    def __init__(
        self, in_ch: int, channels: int, radius: int, stride: int, pool_first: bool = False
    ):
        super().__init__()
        self.pool_first = pool_first
        # the encoder's block, unpacked so the layers keep their flat indices
        self.phi = nn.Sequential(
            *conv_block(in_ch, channels),
            nn.Conv2d(channels, channels, 1, bias=False),  # no bias: empty cells stay zero-ish
        )
        self.radius, self.stride, self.channels = radius, stride, channels
        r = torch.arange(-radius, radius + 1, dtype=torch.float32)
        dy, dx = torch.meshgrid(r, r, indexing="ij")
        # (2, W², 1, 1) window offsets in window units, for the soft-argmax
        self.register_buffer(
            "offsets", torch.stack([dx, dy]).reshape(2, -1, 1, 1) / max(radius, 1), persistent=False
        )

    @property
    def out_channels(self) -> int:
        return (2 * self.radius + 1) ** 2 + 2

    def forward(self, bev0: Tensor, bev1: Tensor) -> Tensor:
        """bev0, bev1: (B, C, H, W) pillar maps of t (ego-compensated) and t+1; returns
        (B, (2r+1)² + 2, H / stride, W / stride): the costs (row-major over (δy, δx)),
        then the soft-argmax (dx, dy), x along the maps' columns and y along their rows
        (as :func:`.voxel.pillar_index` lays them out)."""
        # φ is shared and GroupNorm is per sample: one call over both frames' maps
        both = torch.cat([bev0, bev1])
        if self.pool_first:  # φ over the pooled cells (correlation_pool_first)
            both = self.phi(F.avg_pool2d(both, self.stride))
        else:
            both = F.avg_pool2d(self.phi(both), self.stride)
        a, b = both.split(len(bev0))
        corr = local_costs(a, b, self.radius) * self.channels**-0.5
        weights = corr.softmax(dim=1)
        disp = torch.stack([(weights * o).sum(1) for o in self.offsets], dim=1)
        return torch.cat([corr, disp], dim=1)


def local_costs(a: Tensor, b: Tensor, radius: int) -> Tensor:
    """⟨a(x), b(x + d)⟩ over the channels for every d in the (2r+1)² window, b zero
    outside its map: (B, C, H, W) twice -> (B, (2r+1)², H, W), row-major over (δy, δx).

    The same sums as stacking ``(a * b_pad[..., dy:dy+H, dx:dx+W]).sum(1)`` over the
    window (tests/core/model/test_speedups.py holds it to that, gradients too), with a
    hand-written backward: autograd's would zero-fill and copy a padded map for each of
    the (2r+1)² slices (81 for r = 4), half of the cost volume's time on a CPU."""
    return _LocalCosts.apply(a, b, radius)


class _LocalCosts(torch.autograd.Function):
    @staticmethod
    def forward(ctx, a: Tensor, b: Tensor, r: int) -> Tensor:
        h, w = a.shape[-2:]
        bp = F.pad(b, (r, r, r, r))
        side = 2 * r + 1
        out = a.new_empty((a.shape[0], side * side, h, w))
        tmp = torch.empty_like(a)
        for k in range(side * side):
            dy, dx = divmod(k, side)
            torch.mul(a, bp[:, :, dy : dy + h, dx : dx + w], out=tmp)
            out[:, k] = tmp.sum(1)
        ctx.save_for_backward(a, bp)
        ctx.r = r
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: Tensor):
        a, bp = ctx.saved_tensors
        r, (h, w) = ctx.r, a.shape[-2:]
        side = 2 * r + 1
        ga = torch.zeros_like(a) if ctx.needs_input_grad[0] else None
        gbp = torch.zeros_like(bp) if ctx.needs_input_grad[1] else None
        for k in range(side * side):
            dy, dx = divmod(k, side)
            g = grad[:, k : k + 1]
            if ga is not None:
                ga.addcmul_(g, bp[:, :, dy : dy + h, dx : dx + w])
            if gbp is not None:
                gbp[:, :, dy : dy + h, dx : dx + w].addcmul_(g, a)
        gb = None if gbp is None else gbp[:, :, r : r + h, r : r + w]
        return ga, gb, None
