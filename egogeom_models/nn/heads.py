"""Heatmap + depth head per joint (paper Sec. 4.1): Conv3x3 -> ReLU -> Conv3x3.

One head predicts, for each of ``views`` views and ``J`` joints, a heatmap (softmax logits) and a
depth map on the feature grid. ``views=1`` is the monocular head; the stereo shared head (SH) of
FRAME feeds the concatenated features of both views and sets ``views=2``.

Depth maps are ``depth_init + raw``: the bias starts the expected depth near a body's typical
distance from a head-mounted camera instead of at 0 (a non-positive depth is an invalid joint).

``upsample = n`` inserts ``n`` stages of (bilinear x2 -> Conv3x3 -> ReLU) after the first conv,
so the maps come out at stride ``16 / 2**n``. On small images the stride-16 grid is coarse (6 x 6
cells at 96 px, one cell ~30 degrees of a 190-degree fisheye); a finer grid makes localisation a
matter of finding the joint rather than of regressing its position from a handful of cells. The
soft-argmax and the 2.5D unprojection read the stride from the map size, so nothing else changes.

:class:`SkipHeatmapDepthHead` goes one step further at little cost: the stride-16 features, one
x2 stage, then 1x1 projections of the trunk's stride-8 and stride-4 maps added in (skip
connections, as in a feature pyramid) and a 1x1 output layer, so the maps come out at stride 4
(24 x 24 at 96 px) with the fine maps' own evidence of where edges are.
"""

from __future__ import annotations

from typing import NamedTuple

import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["HeatmapDepthHead", "HeatmapsDepths", "SkipHeatmapDepthHead"]


class HeatmapsDepths(NamedTuple):
    """Output of :class:`HeatmapDepthHead`: each ``(B, V, J, h, w)``."""

    heatmaps: Tensor
    depthmaps: Tensor


class HeatmapDepthHead(nn.Module):
    """``(B, C, h, w)`` features -> heatmaps and depth maps ``(B, V, J, h, w)``.

    Args:
        in_channels: C.
        num_joints: J.
        hidden: channels of the middle layer.
        views: V, the views predicted from one feature map (1 monocular, 2 shared stereo head).
        depth_init: depth (metres) the maps start at.
        upsample: x2 upsampling stages (0: maps on the feature grid).
    """

    def __init__(
        self,
        in_channels: int,
        num_joints: int,
        hidden: int = 256,
        views: int = 1,
        depth_init: float = 1.0,
        upsample: int = 0,
    ) -> None:
        super().__init__()
        if isinstance(upsample, bool) or not isinstance(upsample, int) or not 0 <= upsample <= 4:
            raise ValueError(f"upsample: expected an integer in 0..4, got {upsample!r}")
        for n, v in (
            ("in_channels", in_channels),
            ("num_joints", num_joints),
            ("hidden", hidden),
            ("views", views),
        ):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{n}: expected a positive integer, got {v!r}")
        self.num_joints, self.views, self.depth_init = num_joints, views, float(depth_init)
        self.upsample = upsample
        layers: list[nn.Module] = [nn.Conv2d(in_channels, hidden, 3, padding=1), nn.ReLU(True)]
        for _ in range(upsample):
            layers += [
                nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
                nn.Conv2d(hidden, hidden, 3, padding=1),
                nn.ReLU(inplace=True),
            ]
        layers.append(nn.Conv2d(hidden, 2 * views * num_joints, 3, padding=1))
        self.net = nn.Sequential(*layers)
        # Small last layer: flat heatmaps (soft-argmax at the centre) and depths near depth_init.
        last = self.net[-1]
        assert isinstance(last, nn.Conv2d) and last.bias is not None
        nn.init.normal_(last.weight, std=1e-3)
        nn.init.zeros_(last.bias)

    def forward(self, features: Tensor) -> HeatmapsDepths:
        """``features: (B, C, h, w)`` -> :class:`HeatmapsDepths` of shape ``(B, V, J, h', w')``,
        ``h' = h * 2**upsample`` (same for w)."""
        if features.ndim != 4:
            raise ValueError(f"features: expected shape (B, C, h, w), got {tuple(features.shape)}")
        B = features.shape[0]
        raw = self.net(features)
        h, w = raw.shape[-2:]
        out = raw.view(B, 2, self.views, self.num_joints, h, w)
        return HeatmapsDepths(out[:, 0], out[:, 1] + self.depth_init)

    def extra_repr(self) -> str:
        return (
            f"num_joints={self.num_joints}, views={self.views}, depth_init={self.depth_init}, "
            f"upsample={self.upsample}"
        )


class SkipHeatmapDepthHead(nn.Module):
    """Trunk pyramid ``(f4, f8, f16)`` (strides 4, 8, 16) -> maps ``(B, V, J, h4, w4)`` at
    stride 4 (module docstring).

    Args:
        channels: ``(C4, C8, C16)`` of the three maps (:attr:`ResNetTrunk.pyramid_channels`).
        num_joints, hidden, views, depth_init: as :class:`HeatmapDepthHead`.
    """

    def __init__(
        self,
        channels: tuple[int, int, int],
        num_joints: int,
        hidden: int = 64,
        views: int = 1,
        depth_init: float = 1.0,
    ) -> None:
        super().__init__()
        if len(channels) != 3:
            raise ValueError(f"channels: expected (C4, C8, C16), got {channels!r}")
        named = {"C4": channels[0], "C8": channels[1], "C16": channels[2]}
        named.update(num_joints=num_joints, hidden=hidden, views=views)
        for n, v in named.items():
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{n}: expected a positive integer, got {v!r}")
        c4, c8, c16 = channels
        self.num_joints, self.views, self.depth_init = num_joints, views, float(depth_init)
        self.top = nn.Sequential(
            nn.Conv2d(c16, hidden, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
            nn.Conv2d(hidden, hidden, 3, padding=1),
            nn.ReLU(inplace=True),
        )
        self.lateral8 = nn.Conv2d(c8, hidden, 1)
        self.lateral4 = nn.Conv2d(c4, hidden, 1)
        self.out = nn.Conv2d(hidden, 2 * views * num_joints, 1)
        nn.init.normal_(self.out.weight, std=1e-3)  # flat heatmaps, depths at depth_init
        assert self.out.bias is not None
        nn.init.zeros_(self.out.bias)

    def forward(self, f4: Tensor, f8: Tensor, f16: Tensor) -> HeatmapsDepths:
        m = self.top(f16)
        m = F.interpolate(m, size=f8.shape[-2:], mode="bilinear", align_corners=False)
        m = m + self.lateral8(f8)
        m = F.interpolate(m, size=f4.shape[-2:], mode="bilinear", align_corners=False)
        raw = self.out(F.relu(m + self.lateral4(f4)))
        B, _, h, w = raw.shape
        out = raw.view(B, 2, self.views, self.num_joints, h, w)
        return HeatmapsDepths(out[:, 0], out[:, 1] + self.depth_init)
