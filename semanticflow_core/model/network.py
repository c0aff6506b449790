"""SemanticFlow's network: f⁰, the shared BEV encoder, K GRU_v/GRU_p iterations, heads.

1. The points of t are moved into t+1's coordinates by F_ego (DeFlow/SeFlow do the
   same), so static points already coincide and the network predicts the residual ΔF.
2. A point MLP embeds each point with its height (above the pair's ground with
   ``height_ref = 'ground'``, so the flow does not depend on where the frame's origin
   sits vertically) and its offset from its pillar's centre (and, with ``absolute_xy``,
   its x, y): f⁰ (N, D). All inputs are scaled to order one.
3. f⁰ is averaged into 0.3 m BEV pillars, per frame; the two maps are stacked and run
   through the shared encoder (:mod:`.encoder`). With ``correlation_radius`` > 0, a
   local cost volume between the two maps (:mod:`.correlation`) joins the encoder at
   its first stride-2 level.
4. GRU iterations (eq. 4) over the 3D voxels v = ⌊p / Δ⌋ (eq. 2) of frame t: a voxel's
   state h_v starts as the encoder's feature at its pillar; each iteration GRU_v updates
   h_v from the mean of its points' features, then GRU_p updates each point's feature from
   its voxel's new state. Every iteration's point features are kept (``iterations``).
5. A shared MLP over [f⁰; fᴷ] feeds two linear heads: ΔF (3) and mask logits M (C). The
   output flow is F = F_ego + ΔF. Every input point gets a flow and a label.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from .config import ModelConfig
from .correlation import LocalCorrelation
from .encoder import BEVEncoder
from .gru import gru_cell, input_gates
from .voxel import gather_rows, pillar_index, scatter_mean, voxel_ids


@dataclass(frozen=True)
class ModelBatch:
    """Frame pairs packed for the network; points of all pairs concatenated.

    Attributes:
        pc0: (N, 3) points of t, in t's coordinates.  batch0: (N,) pair index.
        pc1: (M, 3) points of t+1.  batch1: (M,) pair index.
        ego_motion: (B, 4, 4) F_ego of each pair (t -> t+1).
        ground_z: (B,) each pair's ground height in t+1's coordinates (m), which heights
            are measured from when ``ModelConfig.height_ref`` is 'ground'; None reads 0.
    """

    pc0: Tensor
    batch0: Tensor
    pc1: Tensor
    batch1: Tensor
    ego_motion: Tensor
    ground_z: Tensor | None = None

    @property
    def size(self) -> int:
        return int(self.ego_motion.shape[0])

    def to(self, device: torch.device | str) -> ModelBatch:
        gz = None if self.ground_z is None else self.ground_z.to(device)
        return ModelBatch(
            self.pc0.to(device), self.batch0.to(device), self.pc1.to(device),
            self.batch1.to(device), self.ego_motion.to(device), gz,
        )  # fmt: skip

    def ego_flow(self) -> Tensor:
        """(N, 3) flow of the points of t under each pair's F_ego."""
        T = self.ego_motion[self.batch0]
        moved = torch.einsum("nij,nj->ni", T[:, :3, :3], self.pc0) + T[:, :3, 3]
        return moved - self.pc0


@dataclass(frozen=True)
class ModelOutput:
    """flow F (N, 3), residual ΔF (N, 3), mask logits (N, C); ``iterations`` holds
    (flow, logits) after each GRU iteration when asked for (the Trace shows them)."""

    flow: Tensor
    residual: Tensor
    logits: Tensor
    iterations: list[tuple[Tensor, Tensor]] = field(default_factory=list)


_HEIGHT_M = 2.0  # scale of point heights fed to f⁰


def _mlp(cin: int, hidden: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(cin, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, cout))


class SemanticFlowNet(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d, h = cfg.point_dim, cfg.hidden_dim
        self.point_mlp = nn.Sequential(_mlp(5 if cfg.absolute_xy else 3, d, d), nn.ReLU(True))
        widths = tuple(cfg.encoder_channels)
        self.correlation = None
        extra = 0
        if cfg.correlation_radius:
            self.correlation = LocalCorrelation(
                d, cfg.correlation_dim, cfg.correlation_radius, 2, cfg.correlation_pool_first
            )
            extra = widths[1]
            # (2r+1)² costs squeezed to the level's width before they meet its features
            self.correlation_in = nn.Sequential(
                nn.Conv2d(self.correlation.out_channels, extra, 1), nn.ReLU(inplace=True)
            )
        self.encoder = BEVEncoder(2 * d, widths, extra)
        self.to_voxel_state = nn.Linear(self.encoder.out_channels, h)
        self.to_point_state = nn.Linear(d, h)
        self.gru_v = nn.GRUCell(h, h)
        self.gru_p = nn.GRUCell(h, h)
        self.shared = nn.Sequential(_mlp(d + h, h, h), nn.ReLU(inplace=True))
        self.flow_head = nn.Linear(h, 3)
        self.mask_head = nn.Linear(h, cfg.num_classes)
        nn.init.zeros_(self.flow_head.weight)  # start at F = F_ego
        nn.init.zeros_(self.flow_head.bias)

    def grid(self) -> tuple[float, int]:
        """(half width in m, cells per side) of the BEV grid: the training one in train
        mode, ``infer_range_m``'s in eval mode (ModelConfig)."""
        cfg = self.cfg
        half = cfg.range_m if self.training else cfg.eval_range_m()
        return half, cfg.grid_cells(half)

    def _embed(
        self, points: Tensor, batch: Tensor, ground_z: Tensor | None
    ) -> tuple[Tensor, Tensor]:
        cfg = self.cfg
        half, g = self.grid()
        flat, offset = pillar_index(points, batch, cfg.voxel_m, half, g)
        # Inputs of order one: offsets in voxels, heights and positions in units of
        # _HEIGHT_M and range_m (raw metres of ±50 next to offsets of ±0.15 starve the
        # offsets' weights under Adam's shared step size).
        z = points[:, 2:]
        if cfg.height_ref == "ground" and ground_z is not None:
            z = z - ground_z[batch, None]  # above the ground, wherever the ego origin sits
        feats = [offset / cfg.voxel_m, z / _HEIGHT_M]
        if cfg.absolute_xy:
            feats.append(points[:, :2] / cfg.range_m)
        f0 = self.point_mlp(torch.cat(feats, dim=1))
        return f0, flat

    def forward(self, x: ModelBatch, keep_iterations: bool = False) -> ModelOutput:
        cfg, g, b = self.cfg, self.grid()[1], x.size
        ego_flow = x.ego_flow()
        pc0 = x.pc0 + ego_flow  # in t+1's coordinates
        f0, cell0 = self._embed(pc0, x.batch0, x.ground_z)
        f1, cell1 = self._embed(x.pc1, x.batch1, x.ground_z)
        d = f0.shape[1]
        bev = torch.cat(
            [scatter_mean(f0, cell0, b * g * g), scatter_mean(f1, cell1, b * g * g)], dim=1
        )
        # (B, 2D, G, G) in the default layout: the channels-last strides of the view cost
        # a layout change at every convolution that meets a default-layout input (the
        # encoder ran 14 % slower on a CPU)
        bev = bev.view(b, g, g, 2 * d).permute(0, 3, 1, 2).contiguous()
        extra = None
        if self.correlation is not None:
            extra = self.correlation_in(self.correlation(bev[:, :d], bev[:, d:]))
        ctx = self.encoder(bev, extra)
        ctx = ctx.permute(0, 2, 3, 1).reshape(b * g * g, ctx.shape[1])

        grid_pts = pc0
        if cfg.height_ref == "ground" and x.ground_z is not None:
            # voxel layers start at the ground too, so a shifted frame groups alike
            grid_pts = pc0 - F.pad(x.ground_z[x.batch0, None], (2, 0))
        vox, n_vox = voxel_ids(grid_pts, x.batch0, cfg.voxel_m)
        first = torch.full((n_vox,), len(pc0), dtype=torch.long, device=pc0.device)
        first = first.scatter_reduce(0, vox, torch.arange(len(pc0), device=pc0.device), "amin")
        pillar = cell0[first]  # each voxel reads its pillar's context
        h_v = self.to_voxel_state(gather_rows(ctx, pillar))
        f_p = self.to_point_state(f0)
        count = f_p.new_zeros(n_vox).index_add_(0, vox, f_p.new_ones(len(vox)))
        kept = []
        for _ in range(cfg.iterations):
            # gru_v(mean, h_v) and gru_p(h_v[vox], f_p), the input projection of gru_p on
            # the voxels before the gather (:mod:`.gru`)
            mean = scatter_mean(f_p, vox, n_vox, count)
            h_v = gru_cell(self.gru_v, input_gates(self.gru_v, mean), h_v)
            f_p = gru_cell(self.gru_p, gather_rows(input_gates(self.gru_p, h_v), vox), f_p)
            if keep_iterations:
                kept.append(f_p)
        residual, logits = self._heads(f0, f_p)
        iterations = []
        for f in kept:
            r, m = self._heads(f0, f)
            iterations.append(((ego_flow + r).detach(), m.detach()))
        return ModelOutput(ego_flow + residual, residual, logits, iterations)

    def _heads(self, f0: Tensor, f: Tensor) -> tuple[Tensor, Tensor]:
        z = self.shared(torch.cat([f0, f], dim=1))
        return self.flow_head(z), self.mask_head(z)
