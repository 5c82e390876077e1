"""UnrealEgo baseline (Akada et al., ECCV 2022), as the FRAME paper compares against it.

Re-implemented: one ResNet-18 **shared** by both views; a U-Net decoder whose every level sees the
two views' features concatenated on channels (stereo concatenation) and predicts both views'
heatmaps together (15 maps per view, 64 x 64 for 256 x 256 input); then the stereo-heatmap
lifting autoencoder of :mod:`egogeom_models.models.lifting`, trained in two stages
(``stage="heatmap"`` then ``stage="lifting"``).

U-Net (C = trunk width x 4 x expansion): the trunk's layer3 (stride 16, C), layer2 (stride 8,
C/2) and layer1 (stride 4, C/4) of each view; at each level ``cat(left, right)`` ->
(x2 bilinear upsampling of the coarser decoder output, concatenated) -> 2 x (Conv3x3-BN-ReLU);
a 1x1 conv at stride 4 gives ``V * J`` maps. The original's trunk also has ResNet's last stage
(stride 32); egogeom's trunk stops at stride 16 (see :mod:`egogeom_models.nn.trunk`), so the
U-Net here has three levels instead of four.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from egogeom_models.models.lifting import HeatmapLiftingConfig, TwoStageLifter, preset_fields
from egogeom_models.nn.trunk import ResNetTrunk, TrunkConfig
from egogeom_models.registry import register

__all__ = ["UnrealEgoConfig", "UnrealEgo", "StereoUNetHeatmapNet", "unrealego_config"]


@dataclasses.dataclass(frozen=True)
class UnrealEgoConfig(HeatmapLiftingConfig):
    """UnrealEgo settings (fields of :class:`~egogeom_models.models.lifting.HeatmapLiftingConfig`
    plus the decoder).

    Attributes:
        decoder_channels: U-Net decoder widths at strides 16, 8 and 4.
    """

    decoder_channels: tuple[int, int, int] = (256, 128, 64)


_DECODER = {"tiny": (32, 16, 16), "cpu": (64, 32, 32), "paper": (256, 128, 64)}


def unrealego_config(preset: str = "paper", **overrides: Any) -> UnrealEgoConfig:
    """:class:`UnrealEgoConfig` for ``tiny`` (64x48 images), ``cpu`` (96), ``paper`` (256)."""
    fields = preset_fields(preset)
    fields["decoder_channels"] = _DECODER[preset]
    return UnrealEgoConfig(**{**fields, **overrides})


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class StereoUNetHeatmapNet(nn.Module):
    """``(B, V, 3, H, W)`` -> ``(B, V, J, H/4, W/4)``: shared trunk, stereo-concatenated U-Net."""

    def __init__(
        self,
        trunk: TrunkConfig,
        num_joints: int,
        decoder_channels: tuple[int, int, int],
        views: int = 2,
    ) -> None:
        super().__init__()
        if len(tuple(decoder_channels)) != 3:
            raise ValueError(
                f"decoder_channels: expected 3 widths (strides 16, 8, 4), got {decoder_channels!r}"
            )
        self.trunk = ResNetTrunk(trunk)
        self.views, self.num_joints = views, num_joints
        c3 = self.trunk.out_channels
        c2, c1 = c3 // 2, c3 // 4
        d3, d2, d1 = decoder_channels
        self.dec3 = _block(views * c3, d3)
        self.dec2 = _block(views * c2 + d3, d2)
        self.dec1 = _block(views * c1 + d2, d1)
        self.out = nn.Conv2d(d1, views * num_joints, 1)
        assert self.out.bias is not None  # Conv2d's default bias=True
        nn.init.normal_(self.out.weight, std=1e-3)
        nn.init.zeros_(self.out.bias)

    def forward(self, images: Tensor) -> Tensor:
        V = self.views
        if images.ndim != 5 or images.shape[1] != V:
            raise ValueError(
                f"images: expected shape (B, V={V}, 3, H, W), got {tuple(images.shape)}"
            )
        B = images.shape[0]
        t = self.trunk
        f1 = t.layer1(t.stem(images.flatten(0, 1)))  # (B V, C/4, H/4, W/4), one shared pass
        f2 = t.layer2(f1)
        f3 = t.layer3(f2)

        def stereo(f: Tensor) -> Tensor:  # (B V, C, h, w) -> (B, V C, h, w): views on channels
            return f.unflatten(0, (B, V)).flatten(1, 2)

        x = self.dec3(stereo(f3))
        x = F.interpolate(x, size=f2.shape[-2:], mode="bilinear", align_corners=False)
        x = self.dec2(torch.cat([stereo(f2), x], 1))
        x = F.interpolate(x, size=f1.shape[-2:], mode="bilinear", align_corners=False)
        x = self.dec1(torch.cat([stereo(f1), x], 1))
        return self.out(x).unflatten(1, (V, self.num_joints))


@register(UnrealEgoConfig, "unrealego")
class UnrealEgo(TwoStageLifter):
    """See the module docstring; outputs and stages as :class:`TwoStageLifter`."""

    def __init__(self, config: UnrealEgoConfig | None = None) -> None:
        cfg = config or UnrealEgoConfig()
        super().__init__(
            cfg, StereoUNetHeatmapNet(cfg.trunk, cfg.num_joints, cfg.decoder_channels, self.views)
        )
