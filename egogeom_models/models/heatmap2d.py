"""2D heatmap pieces shared by the EgoGlass and UnrealEgo baselines.

* :func:`gaussian_heatmaps`: training targets, one Gaussian per joint on the heatmap grid, centred
  at the joint's pixel mapped to cells with the pixel-centre convention of
  :func:`egogeom.keypoints.pixels_to_cells` (cell ``j`` of a stride-``s`` map is centred on pixel
  ``(j + 0.5) s - 0.5``; a 256 px image and a 64-cell map put cell 0 at pixel 1.5, not 0).
* :func:`heatmap_mse`: the stage-1 loss (mean squared error to the targets, optionally weighted
  per joint).
* :func:`heatmaps_to_pixels`: a soft-argmax readout of heatmaps to image pixels (for
  visualisation and 2D metrics; the baselines' 3D joints come from the lifting autoencoder).
* :class:`DeconvDecoder`: the "simple baseline" upsampling decoder (ConvTranspose 4x4 stride 2,
  BN, ReLU, repeated) from a stride-16 trunk to stride 4, then a 1x1 conv to J heatmaps.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from egogeom._checks import check_floating
from egogeom.keypoints import cells_to_pixels, pixels_to_cells, soft_argmax

__all__ = ["DeconvDecoder", "gaussian_heatmaps", "heatmap_mse", "heatmaps_to_pixels"]


def gaussian_heatmaps(
    uv: Tensor,
    heatmap_size: Sequence[int],
    image_size: Sequence[float],
    sigma: float = 2.0,
    valid: Tensor | None = None,
) -> Tensor:
    """Gaussian heatmap targets ``exp(-|c - c_j|^2 / (2 sigma^2))`` over the cell centres ``c``.

    Args:
        uv: ``(..., J, 2)`` joint pixels (OpenCV convention: pixel centres at integers).
        heatmap_size: ``(w, h)`` cells of the heatmap (x, y order, like ``image_size``).
        image_size: ``(W, H)`` pixels of the image the heatmap covers.
        sigma: standard deviation in cells (> 0).
        valid: optional ``(..., J)`` bool; joints that are not valid get an all-zero map.

    Returns:
        ``(..., J, h, w)`` maps in ``[0, 1]``, the dtype of ``uv``; non-finite ``uv`` gives zeros.
        The peak is the cell whose pixel interval holds the joint (value 1 when the joint sits on
        the cell centre).
    """
    check_floating("uv", uv)
    if uv.ndim < 2 or uv.shape[-1] != 2:
        raise ValueError(f"uv: expected shape (..., J, 2), got {tuple(uv.shape)}")
    if not (isinstance(sigma, (int, float)) and sigma > 0):
        raise ValueError(f"sigma: expected a positive number, got {sigma!r}")
    if len(heatmap_size) != 2 or any(int(s) != s or s < 1 for s in heatmap_size):
        raise ValueError(f"heatmap_size: expected positive integers (w, h), got {heatmap_size!r}")
    w, h = int(heatmap_size[0]), int(heatmap_size[1])
    finite = torch.isfinite(uv).all(-1)
    # Double where: non-finite pixels never enter the arithmetic (no NaN in values or grads).
    safe = torch.where(finite[..., None], uv, torch.zeros_like(uv))
    cells = pixels_to_cells(safe, (w, h), image_size)  # (..., J, 2)
    xs = torch.arange(w, dtype=uv.dtype, device=uv.device)
    ys = torch.arange(h, dtype=uv.dtype, device=uv.device)
    dx2 = (xs - cells[..., 0:1]).square()  # (..., J, w)
    dy2 = (ys - cells[..., 1:2]).square()  # (..., J, h)
    maps = torch.exp(-(dy2[..., :, None] + dx2[..., None, :]) / (2.0 * sigma * sigma))
    keep = finite if valid is None else finite & valid.to(torch.bool)
    return torch.where(keep[..., None, None], maps, torch.zeros_like(maps))


def heatmap_mse(pred: Tensor, target: Tensor, weight: Tensor | None = None) -> Tensor:
    """Mean squared error between ``(..., J, h, w)`` heatmaps, optionally ``(..., J)``-weighted.

    With ``weight`` the per-joint mean map errors are averaged with those weights (a zero total
    weight gives 0, not NaN).
    """
    if pred.shape != target.shape:
        raise ValueError(
            f"heatmap_mse: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ"
        )
    err = (pred - target.to(pred.dtype)).square().mean((-2, -1))  # (..., J)
    if weight is None:
        return err.mean()
    wt = weight.to(err.dtype).expand_as(err)
    return (err * wt).sum() / wt.sum().clamp_min(1e-12)


def heatmaps_to_pixels(heatmaps: Tensor, image_size: Sequence[float], beta: float = 50.0) -> Tensor:
    """Soft-argmax readout: ``(..., J, h, w)`` heatmaps -> ``(..., J, 2)`` image pixels.

    ``beta`` is the softmax temperature (large: close to the arg-max of regressed Gaussians).
    """
    check_floating("heatmaps", heatmaps)
    coords, _ = soft_argmax(heatmaps, beta)
    h, w = heatmaps.shape[-2:]
    return cells_to_pixels(coords, (w, h), image_size)


class DeconvDecoder(nn.Module):
    """``(B, C, h, w)`` features -> ``(B, J, h * 2^n, w * 2^n)`` heatmaps (n = ``len(channels)``).

    Each stage: ConvTranspose2d(4x4, stride 2, padding 1) -> BatchNorm -> ReLU; then a 1x1 conv
    to ``num_joints`` maps. Two stages take a stride-16 trunk to stride 4.

    Args:
        in_channels: C; num_joints: J; channels: widths of the upsampling stages.
    """

    def __init__(
        self, in_channels: int, num_joints: int, channels: Sequence[int] = (256, 256)
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = in_channels
        for co in channels:
            layers += [
                nn.ConvTranspose2d(c, co, 4, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(co),
                nn.ReLU(inplace=True),
            ]
            c = co
        self.up = nn.Sequential(*layers)
        self.out = nn.Conv2d(c, num_joints, 1)
        self.upsample = 2 ** len(tuple(channels))
        assert self.out.bias is not None  # Conv2d's default bias=True
        nn.init.normal_(self.out.weight, std=1e-3)
        nn.init.zeros_(self.out.bias)

    def forward(self, features: Tensor) -> Tensor:
        if features.ndim != 4:
            raise ValueError(f"features: expected shape (B, C, h, w), got {tuple(features.shape)}")
        return self.out(self.up(features))
