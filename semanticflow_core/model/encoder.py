"""The shared BEV encoder: a small U-Net over both frames' pillar features.

In the manner of DeFlow's backbone, the two frames' pillar maps are stacked along the
channels and encoded together, so every cell sees the other frame's structure nearby.
Each level has two 3×3 convolutions; levels are joined by a stride-2 convolution down and
a nearest-neighbour upsampling plus a 3×3 convolution up, with skip connections.
GroupNorm, not BatchNorm: batches are small (1–4 pairs) and the same model must train
on one CPU or under DDP. The receptive field is
:meth:`~semanticflow_core.model.config.ModelConfig.receptive_field_m`
(12.3 m, 41 cells, for three levels of 0.3 m cells: ``tiny`` and ``paper`` alike;
``paper`` is wider, not deeper). With ``extra_ch`` > 0 (the cost volume of
:mod:`.correlation`), extra features are concatenated at the first stride-2 level,
between its two convolutions.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


def conv_block(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    """3×3 convolution, GroupNorm (up to 8 groups that divide ``cout``), ReLU."""
    groups = min(8, cout)
    while cout % groups:
        groups -= 1
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1, bias=False),
        nn.GroupNorm(groups, cout),
        nn.ReLU(inplace=True),
    )


class BEVEncoder(nn.Module):
    def __init__(self, in_ch: int, channels: tuple[int, ...], extra_ch: int = 0):
        super().__init__()
        if extra_ch and len(channels) < 2:
            raise ValueError("extra features need a stride-2 level")
        self.stem = nn.Sequential(
            conv_block(in_ch, channels[0]), conv_block(channels[0], channels[0])
        )
        self.down = nn.ModuleList(
            nn.Sequential(
                conv_block(channels[i], channels[i + 1], stride=2),
                conv_block(channels[i + 1] + (extra_ch if i == 0 else 0), channels[i + 1]),
            )
            for i in range(len(channels) - 1)
        )
        self.up = nn.ModuleList(
            conv_block(channels[i + 1] + channels[i], channels[i])
            for i in reversed(range(len(channels) - 1))
        )
        self.out_channels = channels[0]

    def forward(self, x: Tensor, extra: Tensor | None = None) -> Tensor:
        skips = [self.stem(x)]
        for i, down in enumerate(self.down):
            if i == 0 and extra is not None:
                assert isinstance(down, nn.Sequential)  # (pool, block): the extra joins after
                y = down[0](skips[-1])
                skips.append(down[1](torch.cat([y, extra], dim=1)))
            else:
                skips.append(down(skips[-1]))
        y = skips.pop()
        for up in self.up:
            skip = skips.pop()
            y = nn.functional.interpolate(y, size=skip.shape[-2:], mode="nearest")
            y = up(torch.cat([y, skip], dim=1))
        return y
