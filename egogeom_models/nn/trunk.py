"""ResNet trunk without its last stage (paper Sec. 4.1): stem + layer1..layer3, stride 16.

ResNet-50 gives 1024 channels at stride 16 (a 16 x 16 map for a 256 x 256 image), ResNet-18/34
give 256. The standard widths use torchvision's constructors unchanged (``layer4``, pooling and
the classifier are dropped). ``width`` other than 64 builds the same topology from torchvision's
``BasicBlock``/``Bottleneck`` with all channel counts scaled by ``width / 64`` (and ``blocks``
overrides the blocks per stage): the small CPU variants of the ``tiny``/``cpu`` presets.

Pretrained weights come from a local file only (``torch.load(weights_only=True)`` or
``.safetensors``); nothing is ever downloaded. Keys of ``layer4``/``fc`` in the file are ignored,
every other trunk parameter must be present.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Literal

import torch
from torch import Tensor, nn
from torchvision.models import resnet as tv_resnet

from egogeom_models.fields import added

__all__ = ["TrunkConfig", "ResNetTrunk", "load_state_dict_file"]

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
        weights: optional path of a local ``.pt``/``.pth``/``.safetensors`` state dict
            (torchvision ImageNet keys); never downloaded.
    """

    arch: Arch = "resnet50"
    width: int = 64
    blocks: tuple[int, int, int] | None = None
    stem_width: int | None = added(None)
    weights: str | None = None


def load_state_dict_file(path: str | os.PathLike[str]) -> dict[str, Tensor]:
    """Reads a state dict from a local file, as data only (no pickled code)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"weights: no such file {path!r} (weights are never downloaded)")
    if path.endswith(".safetensors"):
        try:
            from safetensors.torch import load_file
        except ImportError as err:  # pragma: no cover - depends on the environment
            raise ImportError(
                "weights: reading .safetensors needs the 'safetensors' package "
                "(pip install safetensors)"
            ) from err
        return dict(load_file(path))
    obj = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not all(isinstance(v, Tensor) for v in obj.values()):
        raise ValueError(f"weights: {path!r} does not hold a state dict of tensors")
    return obj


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
        if cfg.weights is not None:
            self.load_weights(cfg.weights)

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

    def load_weights(self, path: str | os.PathLike[str]) -> None:
        """Loads torchvision-layout weights (``conv1.*``, ``bn1.*``, ``layer1-3.*``) from a file."""
        state = load_state_dict_file(path)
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
                f"weights: {os.fspath(path)!r} does not match the {self.config.arch} trunk: {err}"
            ) from err
        if missing or unexpected:
            raise ValueError(
                f"weights: {os.fspath(path)!r} does not match the {self.config.arch} trunk "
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
