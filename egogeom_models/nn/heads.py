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
"""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor, nn

__all__ = ["HeatmapDepthHead", "HeatmapsDepths"]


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
