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
    def __init__(self, in_ch: int, channels: int, radius: int, stride: int):
        super().__init__()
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
        a = F.avg_pool2d(self.phi(bev0), self.stride)
        b = F.avg_pool2d(self.phi(bev1), self.stride)
        r, (h, w) = self.radius, a.shape[-2:]
        b = F.pad(b, (r, r, r, r))
        scale = self.channels**-0.5
        costs = [
            (a * b[:, :, dy : dy + h, dx : dx + w]).sum(1) * scale
            for dy in range(2 * r + 1)
            for dx in range(2 * r + 1)
        ]
        corr = torch.stack(costs, dim=1)
        weights = corr.softmax(dim=1)
        disp = torch.stack([(weights * o).sum(1) for o in self.offsets], dim=1)
        return torch.cat([corr, disp], dim=1)
