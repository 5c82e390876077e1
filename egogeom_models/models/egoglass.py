"""EgoGlass baseline (Zhao et al., 3DV 2021), as the FRAME paper compares against it.

Re-implemented: a ResNet-18 2D heatmap network **per view** (separate weights for the left and
right cameras), then the stereo-heatmap lifting autoencoder of
:mod:`egogeom_models.models.lifting` (MPJPE + bone-direction cosine + heatmap reconstruction),
trained in two stages (``stage="heatmap"`` then ``stage="lifting"``).

Heatmap network (one per view): :class:`~egogeom_models.nn.ResNetTrunk` (stem + layer1..3,
stride 16) -> :class:`~egogeom_models.models.heatmap2d.DeconvDecoder` (two ConvTranspose 4x4
stride-2 stages -> stride 4) -> J heatmaps: 15 maps of 64 x 64 for a 256 x 256 image.

Omitted: EgoGlass's body-part segmentation branch (an auxiliary 2D task needing part labels the
FRAME data does not provide); the joints come from the heatmaps and the lifter alone.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
from torch import Tensor, nn

from egogeom_models.models.heatmap2d import DeconvDecoder
from egogeom_models.models.lifting import HeatmapLiftingConfig, TwoStageLifter, preset_fields
from egogeom_models.nn.trunk import ResNetTrunk, TrunkConfig
from egogeom_models.registry import register

__all__ = ["EgoGlassConfig", "EgoGlass", "PerViewHeatmapNet", "egoglass_config"]


@dataclasses.dataclass(frozen=True)
class EgoGlassConfig(HeatmapLiftingConfig):
    """EgoGlass settings (fields of :class:`~egogeom_models.models.lifting.HeatmapLiftingConfig`
    plus the decoder).

    Attributes:
        decoder_channels: widths of the two upsampling stages (stride 16 -> 4).
    """

    decoder_channels: tuple[int, int] = (256, 256)


_DECODER = {"tiny": (32, 32), "cpu": (64, 64), "paper": (256, 256)}


def egoglass_config(preset: str = "paper", **overrides: Any) -> EgoGlassConfig:
    """:class:`EgoGlassConfig` for ``tiny`` (64x48 images), ``cpu`` (96), ``paper`` (256)."""
    fields = preset_fields(preset)
    fields["decoder_channels"] = _DECODER[preset]
    return EgoGlassConfig(**{**fields, **overrides})


class PerViewHeatmapNet(nn.Module):
    """``(B, V, 3, H, W)`` -> ``(B, V, J, H/4, W/4)`` with one trunk + decoder per view."""

    def __init__(
        self, trunk: TrunkConfig, num_joints: int, decoder_channels: tuple[int, ...], views: int = 2
    ) -> None:
        super().__init__()
        nets = []
        for _ in range(views):
            t = ResNetTrunk(trunk)
            nets.append(
                nn.Sequential(t, DeconvDecoder(t.out_channels, num_joints, decoder_channels))
            )
        self.nets = nn.ModuleList(nets)
        if len(tuple(decoder_channels)) != 2:
            raise ValueError(
                f"decoder_channels: expected two stages (stride 16 -> 4), got {decoder_channels!r}"
            )

    def forward(self, images: Tensor) -> Tensor:
        if images.ndim != 5 or images.shape[1] != len(self.nets):
            raise ValueError(
                f"images: expected (B, V={len(self.nets)}, 3, H, W), got {tuple(images.shape)}"
            )
        return torch.stack([net(images[:, v]) for v, net in enumerate(self.nets)], 1)


@register(EgoGlassConfig, "egoglass")
class EgoGlass(TwoStageLifter):
    """See the module docstring; outputs and stages as :class:`TwoStageLifter`."""

    def __init__(self, config: EgoGlassConfig | None = None) -> None:
        cfg = config or EgoGlassConfig()
        super().__init__(
            cfg, PerViewHeatmapNet(cfg.trunk, cfg.num_joints, cfg.decoder_channels, self.views)
        )
