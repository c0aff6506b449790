"""Network configuration and its named presets."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..config import Config, param
from ..errors import InputError


@dataclass(frozen=True)
class ModelConfig(Config):
    """SemanticFlow's network (DESIGN.md: voxelise, embed, encode, K GRU iterations, heads)."""

    voxel_m: float = param(
        0.3,
        "voxel size Δ of eq. 2 (m), for the BEV pillars and the GRU voxels",
        lo=0.05,
        hi=2.0,
        lo_open=True,
    )
    range_m: float = param(
        51.2,
        "half width of the square BEV grid (m); points outside it read the nearest border cell",
        lo=5.0,
        hi=200.0,
    )
    infer_range_m: float = param(
        0.0,
        "half width of the BEV grid, and of the crop, at inference (m); 0 = range_m. With "
        "absolute_xy off the network is translation-equivariant, so a grid wider than the "
        "training one runs the same weights over more of the sweep at no cost to the "
        "training step: tiny trains at 32 m and predicts the 35 m evaluation box "
        "(docs/experiments/2026-12-24-range-35m.md)",
        lo=0.0,
        hi=200.0,
    )
    point_dim: int = param(32, "f⁰ channels of the point MLP", lo=4, hi=512)
    encoder_channels: tuple[int, ...] = (32, 64, 128)
    hidden_dim: int = param(64, "GRU_v / GRU_p state size", lo=4, hi=1024)
    iterations: int = param(4, "K, the number of GRU_v/GRU_p refinement iterations", lo=1, hi=16)
    num_classes: int = param(64, "C mask slots; class 0 is the static background", lo=2, hi=256)
    absolute_xy: bool = param(
        False,
        "feed the absolute x, y to f⁰ (the paper's f⁰ = MLP(p)); off, f⁰ sees only the "
        "height and the offset inside the pillar, so the network is translation-equivariant "
        "and cannot memorise where its training scenes' objects were (docs/model.md)",
    )
    height_ref: str = param(
        "ground",
        "what f⁰'s heights are measured from: 'ground', each pair's ground height "
        "(geometry.ground_height of frame t+1, given in the batch), so a frame shifted "
        "vertically gets the same flow; 'ego', the raw z of the ego frame (checkpoints made "
        "before this setting, whose flow changed with the frame's height: docs/model.md)",
        choices=("ground", "ego"),
    )

    correlation_radius: int = param(
        0,
        "r of the local cost volume between the two frames' pillar maps, in cells of the "
        "encoder's first stride-2 level (2Δ); 0 = off, the paper's stacked maps alone "
        "(model/correlation.py, docs/model.md)",
        lo=0,
        hi=8,
    )
    correlation_dim: int = param(
        16, "channels of the features the cost volume correlates", lo=1, hi=256
    )
    correlation_pool_first: bool = param(
        False,
        "pool the pillar maps to the cost volume's cells before its feature convolution φ, "
        "not after: φ then runs on a quarter of the cells (a faster step, another network; "
        "docs/experiments/2026-12-21-train-speed-cpu.md)",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.correlation_radius and len(self.encoder_channels) < 2:
            raise InputError(
                "ModelConfig.correlation_radius", "needs an encoder with a stride-2 level"
            )
        if self.infer_range_m and self.absolute_xy:
            raise InputError(
                "ModelConfig.infer_range_m",
                "needs absolute_xy off: a network that sees x, y is not translation-equivariant",
            )
        if not self.encoder_channels or any(c < 1 for c in self.encoder_channels):
            raise InputError("ModelConfig.encoder_channels", "needs at least one positive width")

    @property
    def grid_size(self) -> int:
        """BEV cells per side in training, rounded up so every encoder level halves it
        exactly."""
        return self.grid_cells(self.range_m)

    def eval_range_m(self) -> float:
        """The grid's half width at inference: ``infer_range_m`` rounded up to ``range_m``
        plus a whole number of the encoder's coarsest cells, else ``range_m``. The grid
        starts at −half width, so any other width moves every pillar's boundaries against
        the points and the network sees other pillars: a 35.2 m grid gave the AV2 pair's
        close car 0.58 m where the 32 m one gave 0.64."""
        if not self.infer_range_m or self.infer_range_m <= self.range_m:
            return self.range_m
        step = self.voxel_m * 2 ** (len(self.encoder_channels) - 1)
        return self.range_m + math.ceil((self.infer_range_m - self.range_m) / step - 1e-9) * step

    def grid_cells(self, range_m: float) -> int:
        """BEV cells per side of a grid of half width ``range_m`` (see grid_size)."""
        step = 2 ** (len(self.encoder_channels) - 1)
        cells = int(round(2 * range_m / self.voxel_m))
        return -(-cells // step) * step

    def receptive_field_m(self) -> float:
        """Receptive field of the BEV encoder in metres (two 3×3 convs per level, stride 2
        between levels, mirrored on the way up)."""
        rf, jump = 1, 1
        levels = len(self.encoder_channels)
        for level in range(levels):
            for _ in range(2):
                rf += 2 * jump
            if level < levels - 1:
                rf += 2 * jump  # the stride-2 3×3 conv
                jump *= 2
        for _ in range(levels - 1):  # decoder: one 3×3 conv per level back up
            jump //= 2
            rf += 2 * jump
        return rf * self.voxel_m


MODEL_PRESETS: dict[str, ModelConfig] = {
    # Trains on a 2-core CPU in minutes: a 32 m grid, small widths, 16 mask slots, and
    # the cost volume (r = 4 cells of 0.6 m), which the shipped tiny.pt was selected with.
    "tiny": ModelConfig(
        range_m=32.0,
        point_dim=16,
        encoder_channels=(16, 32, 64),
        hidden_dim=32,
        iterations=4,
        num_classes=16,
        correlation_radius=4,
    ),
    # DeFlow-sized, for a GPU; the paper's stacked maps, no cost volume.
    "paper": ModelConfig(),
}
