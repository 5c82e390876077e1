"""A light feature pyramid on a full ResNet (all four stages) down to stride 4.

EgoPoseFormer's stage-2 sampling wants fine features: :class:`LightFPN` runs a ResNet
(stem + layer1..layer4, strides 4, 8, 16, 32), maps every stage to ``channels`` with a 1x1
lateral conv, merges top-down (nearest 2x upsampling + sum, as in FPN) and smooths the stride-4
sum with one 3x3 conv. Only the stride-4 map is returned:
``(B, 3, H, W) -> (B, channels, H/4, W/4)``.

Any H, W that are multiples of 4 are accepted: the input is zero-padded at the bottom and right
to multiples of 32 (the coarsest stage) and the output cropped back to ``(H/4, W/4)``. Padding
only there keeps the pixel -> feature mapping ``u_f = (u + 0.5) / 4 - 0.5`` of the unpadded image
exact, so features sampled at projected joints stay where they belong; zero is the mean colour
of the normalized image, the same value the convolutions pad with.

Stem and layer1..layer3 are :class:`~egogeom_models.nn.trunk.ResNetTrunk` (same widths, same
weights loader); ``layer4`` is built here from torchvision's block of the same architecture
(8 x width planes, stride 2). Pretrained weights (``FPNConfig.trunk.weights``, any source of
:mod:`egogeom_models.nn.pretrained`) fill all four stages (keys ``layer4.*`` included); like the
trunk's, they are loaded by :func:`~egogeom_models.nn.pretrained.load_pretrained` when a fresh
training run starts, never when the module is built.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import torch.nn.functional as F
from torch import Tensor, nn

from egogeom_models.nn.trunk import _SPECS, ResNetTrunk, TrunkConfig, first_mismatch

__all__ = ["FPNConfig", "LightFPN"]

# layer4 blocks of torchvision's architectures (the trunk holds layer1..layer3 only).
_LAYER4_BLOCKS = {"resnet18": 2, "resnet34": 3, "resnet50": 3}


@dataclasses.dataclass(frozen=True)
class FPNConfig:
    """Backbone + neck settings.

    Attributes:
        trunk: the ResNet of stem + layer1..3 (EgoPoseFormer: ResNet-18 at width 64); its
            ``weights`` source also provides ``layer4.*``.
        layer4_blocks: blocks of layer4 (None: the architecture's own).
        channels: output (and lateral) channels of the pyramid (128 in EgoPoseFormer).
    """

    trunk: TrunkConfig = dataclasses.field(default_factory=lambda: TrunkConfig(arch="resnet18"))
    layer4_blocks: int | None = None
    channels: int = 128


class LightFPN(nn.Module):
    """``(B, 3, H, W)`` normalized images -> ``(B, channels, H/4, W/4)`` (H, W multiples of 4).

    Args:
        config: :class:`FPNConfig`.
    """

    stride = 4
    #: Inputs are padded to multiples of this (the coarsest stage).
    multiple = 32

    def __init__(self, config: FPNConfig | None = None) -> None:
        super().__init__()
        cfg = config or FPNConfig()
        if not isinstance(cfg.channels, int) or cfg.channels < 1:
            raise ValueError(f"channels: expected a positive integer, got {cfg.channels!r}")
        self.config = cfg
        # The source belongs to this module (it fills layer4 too): the inner trunk has none, so
        # load_pretrained loads the source once, through load_state below.
        self.trunk = ResNetTrunk(dataclasses.replace(cfg.trunk, weights=None))
        block, _ = _SPECS[cfg.trunk.arch]
        n4 = cfg.layer4_blocks if cfg.layer4_blocks is not None else _LAYER4_BLOCKS[cfg.trunk.arch]
        if not isinstance(n4, int) or n4 < 1:
            raise ValueError(f"layer4_blocks: expected a positive integer, got {n4!r}")
        exp = block.expansion  # type: ignore[attr-defined]
        w = cfg.trunk.width
        self.trunk._inplanes = self.trunk.out_channels
        self.layer4 = self.trunk._make_layer(block, 8 * w, n4, 2)
        for m in self.layer4.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        stage_channels = (w * exp, 2 * w * exp, 4 * w * exp, 8 * w * exp)
        c = cfg.channels
        self.lateral = nn.ModuleList(nn.Conv2d(ci, c, 1) for ci in stage_channels)
        self.smooth = nn.Sequential(
            nn.Conv2d(c, c, 3, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True)
        )
        self.out_channels = c

    def load_state(self, state: Mapping[str, Tensor], source: str) -> None:
        """Copies torchvision-layout ResNet weights (stem, layer1..4; ``fc`` ignored) into the
        four stages; ``source`` names them in the errors."""
        self.trunk.load_state(state, source)
        l4 = {k[len("layer4.") :]: v for k, v in state.items() if k.startswith("layer4.")}
        try:
            self.layer4.load_state_dict(l4, strict=True)
        except RuntimeError as err:
            raise ValueError(
                f"weights: {source} does not match layer4: {first_mismatch(err)}"
            ) from err

    def forward(self, images: Tensor) -> Tensor:
        """``images: (B, 3, H, W)`` -> ``(B, channels, H/4, W/4)``."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images: expected shape (B, 3, H, W), got {tuple(images.shape)}")
        H, W = images.shape[-2:]
        if H % self.stride or W % self.stride:
            raise ValueError(
                f"images: height and width must be multiples of {self.stride}, got {H}x{W}"
            )
        m = self.multiple
        pad_h, pad_w = -H % m, -W % m
        if pad_h or pad_w:
            images = F.pad(images, (0, pad_w, 0, pad_h))
        t = self.trunk
        c2 = t.layer1(t.stem(images))
        c3 = t.layer2(c2)
        c4 = t.layer3(c3)
        c5 = self.layer4(c4)
        x = self.lateral[3](c5)
        for lat, c in zip(self.lateral[2::-1], (c4, c3, c2), strict=True):
            x = lat(c) + F.interpolate(x, size=c.shape[-2:], mode="nearest")
        return self.smooth(x)[..., : H // self.stride, : W // self.stride]
