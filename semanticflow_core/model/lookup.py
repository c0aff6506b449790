"""Per-point correlation lookups at the current flow estimate (beyond the paper; RAFT's).

The paper's GRU iterations refine each point's state from its voxel's, but never look
at frame t+1 again, so an iteration cannot check its own estimate. Here, before each
GRU_p update, every point of t compares its feature with frame t+1's features in a
(2l+1)² window of BEV cells centred where its current flow puts it:
corr_i(δ) = ⟨ψ(B₀)(p_i), ψ(B₁)(p_i + F̂_i + δ·Δ)⟩ / √c, sampled bilinearly, with ψ a
small convolution shared by both frames. The costs enter GRU_p beside the voxel state,
so each iteration sees whether the match improves around its estimate. As in RAFT the
estimate is detached between iterations: the lookup position is an input, not a path
for gradients.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F


class FlowLookup(nn.Module):
    def __init__(self, in_ch: int, channels: int, radius: int):
        super().__init__()
        self.psi = nn.Sequential(
            nn.Conv2d(in_ch, channels, 3, 1, 1),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 1),
        )
        self.radius, self.channels = radius, channels
        r = torch.arange(-radius, radius + 1, dtype=torch.float32)
        dy, dx = torch.meshgrid(r, r, indexing="ij")
        self.register_buffer("window", torch.stack([dx, dy], -1).reshape(-1, 2), persistent=False)

    @property
    def out_channels(self) -> int:
        return (2 * self.radius + 1) ** 2

    def features(self, bev0: Tensor, bev1: Tensor) -> tuple[Tensor, Tensor]:
        """ψ of both (B, C, G, G) maps (rows y, columns x, as :func:`.voxel.pillar_index`)."""
        return self.psi(bev0), self.psi(bev1)

    def forward(
        self,
        feat0: Tensor,
        feat1: Tensor,
        cell0: Tensor,
        where: Tensor,
        batch: Tensor,
        voxel_m: float,
        range_m: float,
    ) -> Tensor:
        """(N, (2l+1)²) costs of each point of t (flat cell ``cell0``) against frame t+1's
        features around ``where`` (N, 2), the x, y its current flow puts it at."""
        b, c, g, _ = feat1.shape
        # Points padded per pair into (B, P) so one grid_sample serves the batch; the
        # dot products are taken in grid_sample's (B, c, P, W²) layout, since gathering
        # (N, W², c) first cost more than the sampling itself.
        counts = torch.bincount(batch, minlength=b)
        order = torch.argsort(batch, stable=True)
        starts = torch.cumsum(counts, 0) - counts
        slot = torch.empty_like(batch)
        slot[order] = torch.arange(len(batch), device=batch.device) - starts[batch[order]]
        p = int(counts.max()) if len(batch) else 0
        cells = (where / voxel_m + range_m / voxel_m)[:, None, :] + self.window  # (N, W², 2)
        grid = torch.zeros(b, p, self.out_channels, 2, dtype=where.dtype, device=where.device)
        grid[batch, slot] = cells * (2.0 / g) - 1.0  # align_corners=False: centres at k + ½
        sampled = F.grid_sample(feat1, grid, "bilinear", "zeros", align_corners=False)
        own = torch.zeros(b, p, c, dtype=feat0.dtype, device=feat0.device)
        own[batch, slot] = feat0.permute(0, 2, 3, 1).reshape(-1, c)[cell0]
        costs = torch.einsum("bcpw,bpc->bpw", sampled, own) * self.channels**-0.5
        return costs[batch, slot]
