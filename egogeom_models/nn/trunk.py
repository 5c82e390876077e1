"""ResNet trunk without its last stage (paper Sec. 4.1): stem + layer1..layer3, stride 16.

ResNet-50 gives 1024 channels at stride 16 (a 16 x 16 map for a 256 x 256 image), ResNet-18/34
give 256. The standard widths use torchvision's constructors unchanged (``layer4``, pooling and
the classifier are dropped). ``width`` other than 64 builds the same topology from torchvision's
``BasicBlock``/``Bottleneck`` with all channel counts scaled by ``width / 64`` (and ``blocks``
overrides the blocks per stage): the small CPU variants of the ``tiny``/``cpu`` presets.

``TrunkConfig.weights`` names a pretrained-weights source (torchvision, timm or a local file,
:mod:`egogeom_models.nn.pretrained`). Building a trunk never reads it:
:func:`~egogeom_models.nn.pretrained.load_pretrained` copies the source into the trunk once, at
the start of a fresh training run, through :meth:`ResNetTrunk.load_state` (torchvision-layout
keys; ``layer4``/``fc`` ignored, every other trunk parameter must be present).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Literal

from torch import Tensor, nn
from torchvision.models import resnet as tv_resnet

from egogeom_models.fields import added

__all__ = ["TrunkConfig", "ResNetTrunk"]

Arch = Literal["resnet18", "resnet34", "resnet50"]

_SPECS: dict[str, tuple[type[nn.Module], tuple[int, int, int]]] = {
    "resnet18": (tv_resnet.BasicBlock, (2, 2, 2)),
    "resnet34": (tv_resnet.BasicBlock, (3, 4, 6)),
    "resnet50": (tv_resnet.Bottleneck, (3, 4, 6)),
}


@dataclasses.dataclass(frozen=True)
class TrunkConfig:
    """Trunk architecture.

    Attributes:
        arch: ``"resnet18"``, ``"resnet34"`` or ``"resnet50"`` (the paper's).
        width: stem width (64 = torchvision's; smaller scales every stage, CPU presets).
        blocks: blocks of layer1..layer3 (None: the architecture's own).
        stem_width: channels of the 7x7 stem (None: ``width``; timm's ResNets keep a 64-wide
            stem whatever their stage widths).
        weights: optional pretrained-weights source: ``"torchvision:IMAGENET1K_V2"``,
            ``"timm:resnet50.fb_swsl_ig1b_ft_in1k"`` or the path of a local state dict
            (:mod:`egogeom_models.nn.pretrained`). Read only when a fresh training run starts,
            never when the trunk is built; not part of a run's or a cache's identity.
    """

    arch: Arch = "resnet50"
    width: int = 64
    blocks: tuple[int, int, int] | None = None
    stem_width: int | None = added(None)
    weights: str | None = None


def first_mismatch(err: RuntimeError) -> str:
    """The first line of torch's multi-line ``load_state_dict`` error, and how many follow (for
    one-line errors)."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    details = lines[1:] or lines
    more = f" (and {len(details) - 1} more)" if len(details) > 1 else ""
    return details[0] + more


class ResNetTrunk(nn.Module):
    """``(B, 3, H, W) -> (B, C, ceil(H / 16), ceil(W / 16))`` features (C = :attr:`out_channels`).

    Args:
        config: :class:`TrunkConfig`.
    """

    stride = 16

    def __init__(self, config: TrunkConfig | None = None) -> None:
        super().__init__()
        cfg = config or TrunkConfig()
        if cfg.arch not in _SPECS:
            raise ValueError(f"arch: expected one of {sorted(_SPECS)}, got {cfg.arch!r}")
        if not isinstance(cfg.width, int) or cfg.width < 4 or cfg.width % 4:
            raise ValueError(f"width: expected a positive multiple of 4, got {cfg.width!r}")
        block, default_blocks = _SPECS[cfg.arch]
        blocks = tuple(cfg.blocks) if cfg.blocks is not None else default_blocks
        if len(blocks) != 3 or any(not isinstance(b, int) or b < 1 for b in blocks):
            raise ValueError(f"blocks: expected three positive integers, got {cfg.blocks!r}")
        stem = cfg.width if cfg.stem_width is None else cfg.stem_width
        if isinstance(stem, bool) or not isinstance(stem, int) or stem < 1:
            raise ValueError(f"stem_width: expected a positive integer, got {cfg.stem_width!r}")
        self.config = cfg
        expansion = block.expansion  # type: ignore[attr-defined]
        if cfg.width == 64 and blocks == default_blocks and stem == 64:
            net = getattr(tv_resnet, cfg.arch)(weights=None)
            self.stem = nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool)
            self.layer1, self.layer2, self.layer3 = net.layer1, net.layer2, net.layer3
        else:
            w = cfg.width
            self.stem = nn.Sequential(
                nn.Conv2d(3, stem, 7, 2, 3, bias=False),
                nn.BatchNorm2d(stem),
                nn.ReLU(inplace=True),
                nn.MaxPool2d(3, 2, 1),
            )
            self._inplanes = stem
            self.layer1 = self._make_layer(block, w, blocks[0], 1)
            self.layer2 = self._make_layer(block, 2 * w, blocks[1], 2)
            self.layer3 = self._make_layer(block, 4 * w, blocks[2], 2)
            self._init_weights()
        self.out_channels = 4 * cfg.width * expansion
        #: channels of :meth:`pyramid`'s three maps (strides 4, 8, 16)
        self.pyramid_channels = tuple(k * cfg.width * expansion for k in (1, 2, 4))

    def _make_layer(
        self, block: type[nn.Module], planes: int, n: int, stride: int
    ) -> nn.Sequential:
        expansion = block.expansion  # type: ignore[attr-defined]
        down = None
        if stride != 1 or self._inplanes != planes * expansion:
            down = nn.Sequential(
                nn.Conv2d(self._inplanes, planes * expansion, 1, stride, bias=False),
                nn.BatchNorm2d(planes * expansion),
            )
        layers = [block(self._inplanes, planes, stride, down)]
        self._inplanes = planes * expansion
        layers += [block(self._inplanes, planes) for _ in range(n - 1)]
        return nn.Sequential(*layers)

    def _init_weights(self) -> None:
        # torchvision's ResNet initialisation (Kaiming fan-out convs, unit BN).
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def load_state(self, state: Mapping[str, Tensor], source: str) -> None:
        """Copies torchvision-layout ResNet weights (``conv1.*``, ``bn1.*``, ``layer1-3.*``; timm's
        plain ResNets use the same keys) into the trunk; ``layer4.*``/``fc.*`` are ignored.

        Args:
            state: the state dict; source: what it came from, for the errors.
        """
        rename = {"conv1.": "stem.0.", "bn1.": "stem.1."}
        mine: dict[str, Tensor] = {}
        for k, v in state.items():
            if k.startswith(("layer4.", "fc.")):
                continue
            for a, b in rename.items():
                if k.startswith(a):
                    k = b + k[len(a) :]
            mine[k] = v
        try:
            missing, unexpected = self.load_state_dict(mine, strict=False)
        except RuntimeError as err:  # shape mismatches
            raise ValueError(
                f"weights: {source} does not match the {self.config.arch} trunk "
                f"(width {self.config.width}): {first_mismatch(err)}"
            ) from err
        if missing or unexpected:
            raise ValueError(
                f"weights: {source} does not match the {self.config.arch} trunk "
                f"(missing {missing[:5]}..., unexpected {unexpected[:5]}...)"
            )

    def forward(self, images: Tensor) -> Tensor:
        """``images: (B, 3, H, W)`` normalized float -> ``(B, C, H/16, W/16)``."""
        return self.pyramid(images)[-1]

    def pyramid(self, images: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """The outputs of layer1, layer2 and layer3: strides 4, 8 and 16, channels
        :attr:`pyramid_channels` (for heads with skip connections)."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images: expected shape (B, 3, H, W), got {tuple(images.shape)}")
        f4 = self.layer1(self.stem(images))
        f8 = self.layer2(f4)
        return f4, f8, self.layer3(f8)
