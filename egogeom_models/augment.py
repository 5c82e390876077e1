"""Photometric augmentation of training images: new looks, same geometry.

A first stage trained on a few actors learns their clothes and rooms instead of the body. Changing
how each image *looks* -- exposure, contrast, white balance, saturation, gamma, sensor noise --
without moving a pixel keeps every label exact (the fisheye geometry, the 2D joints and the
camera are untouched), so it is the augmentation that is always safe for a calibrated camera.

Per image (every frame and view drawn independently), with strength ``s`` in [0, 1]:

* brightness gain ``exp(U(-0.4, 0.4) s)`` and contrast ``exp(U(-0.4, 0.4) s)`` about the
  image's mean grey level;
* white balance: per-channel gains ``exp(U(-0.15, 0.15) s)``;
* saturation ``exp(U(-0.6, 0.6) s)`` toward/away from the grey image, and grey entirely with
  probability ``0.1 s``;
* gamma ``exp(U(-0.3, 0.3) s)``;
* Gaussian noise of standard deviation ``U(0, 6 s)`` grey levels.

Black pixels outside the fisheye's image circle stay black (they carry no scene): the gains
multiply, and the noise is masked to the circle. The draw is a pure function of ``seed`` and the
tensor shape (a :class:`torch.Generator`), so a resumed run augments its batches exactly like an
uninterrupted one.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["photometric_augment"]


def _uniform(gen: torch.Generator, shape: tuple[int, ...], half: float) -> Tensor:
    return (torch.rand(shape, generator=gen, dtype=torch.float32) * 2.0 - 1.0) * half


def photometric_augment(images: Tensor, strength: float, seed: int) -> Tensor:
    """Random photometric changes of uint8 images.

    Args:
        images: ``(..., 3, H, W)`` uint8 (e.g. a batch ``(B, T, V, 3, H, W)``).
        strength: ``s`` in [0, 1] (0: the input unchanged).
        seed: seeds the draw (e.g. a run seed and step combined).

    Returns:
        ``(..., 3, H, W)`` uint8, same device.
    """
    if not isinstance(images, Tensor) or images.dtype != torch.uint8:
        raise TypeError(f"images: expected a uint8 tensor, got {getattr(images, 'dtype', images)}")
    if images.ndim < 3 or images.shape[-3] != 3:
        raise ValueError(f"images: expected shape (..., 3, H, W), got {tuple(images.shape)}")
    s = float(strength)
    if not 0.0 <= s <= 1.0:
        raise ValueError(f"strength: expected a value in [0, 1], got {strength!r}")
    if s == 0.0 or images.numel() == 0:
        return images
    gen = torch.Generator().manual_seed(int(seed) & (2**63 - 1))
    lead = tuple(images.shape[:-3])
    one = (*lead, 1, 1, 1)
    x = images.to(torch.float32) / 255.0
    inside = (images.amax(dim=-3, keepdim=True) > 0).to(x.dtype)  # the image circle
    area = inside.sum(dim=(-3, -2, -1), keepdim=True).clamp_min(1.0)
    grey = x.mean(dim=-3, keepdim=True)
    mean = (grey * inside).sum(dim=(-3, -2, -1), keepdim=True) / area
    brightness = torch.exp(_uniform(gen, one, 0.4 * s))
    contrast = torch.exp(_uniform(gen, one, 0.4 * s))
    balance = torch.exp(_uniform(gen, (*lead, 3, 1, 1), 0.15 * s))
    saturation = torch.exp(_uniform(gen, one, 0.6 * s))
    to_grey = torch.rand(one, generator=gen) < 0.1 * s
    saturation = torch.where(to_grey, torch.zeros_like(saturation), saturation)
    gamma = torch.exp(_uniform(gen, one, 0.3 * s))
    noise_std = torch.rand(one, generator=gen) * (6.0 * s / 255.0)
    noise = torch.randn(images.shape, generator=gen, dtype=torch.float32)
    dev = images.device
    brightness, contrast, balance = brightness.to(dev), contrast.to(dev), balance.to(dev)
    saturation, gamma, noise_std, noise = (
        saturation.to(dev),
        gamma.to(dev),
        noise_std.to(dev),
        noise.to(dev),
    )
    x = x * balance
    grey = x.mean(dim=-3, keepdim=True)
    x = grey + (x - grey) * saturation
    x = (mean + (x - mean) * contrast) * brightness
    x = x.clamp(0.0, 1.0).pow(gamma)
    x = (x + noise * noise_std) * inside
    return (x.clamp(0.0, 1.0) * 255.0).round().to(torch.uint8)
