"""Augmentation of training images that keeps every label exact: new looks, same geometry.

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
* Gaussian noise of standard deviation ``U(0, 6 s)`` grey levels, one value per pixel for the
  three channels (luminance noise).

Black pixels outside the fisheye's image circle stay black (they carry no scene): the gains
multiply, and the noise is masked to the circle. The draw is a pure function of ``seed`` and the
tensor shape (a :class:`torch.Generator`), so a resumed run augments its batches exactly like an
uninterrupted one.

Two more changes that move no pixel of the body's geometry either:

* :func:`shuffle_channels`: a random permutation of the RGB channels per image. A red shirt
  becomes blue or green, so the colour of one actor's clothes stops being a cue for who (and
  hence which motion) is in the image.
* :func:`cutout`: one rectangle per image, of random size and flat random colour, pasted inside
  the image circle: an occluder, so that no joint is located from one patch of evidence only.
  The labels stay those of the unoccluded scene, as for a real occluder.

On validation actors of the demo's data (46 training actors, 7 validation actors, 3,000 steps),
channel shuffling and cutout (probability 0.5, sides 1/12 to 1/3 of the image) on top of the
photometric changes (strength 0.5) took the first stage from 320 to 301 mm (mean pose 384 mm).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["photometric_augment", "shuffle_channels", "cutout", "augment_images"]


def _uniform(gen: torch.Generator, shape: tuple[int, ...], half: float) -> Tensor:
    return (torch.rand(shape, generator=gen, dtype=torch.float32) * 2.0 - 1.0) * half


def _check_images(images: Tensor) -> None:
    if not isinstance(images, Tensor) or images.dtype != torch.uint8:
        raise TypeError(f"images: expected a uint8 tensor, got {getattr(images, 'dtype', images)}")
    if images.ndim < 3 or images.shape[-3] != 3:
        raise ValueError(f"images: expected shape (..., 3, H, W), got {tuple(images.shape)}")


def _probability(name: str, p: float) -> float:
    p = float(p)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{name}: expected a probability in [0, 1], got {p!r}")
    return p


def photometric_augment(images: Tensor, strength: float, seed: int) -> Tensor:
    """Random photometric changes of uint8 images.

    Args:
        images: ``(..., 3, H, W)`` uint8 (e.g. a batch ``(B, T, V, 3, H, W)``).
        strength: ``s`` in [0, 1] (0: the input unchanged).
        seed: seeds the draw (e.g. a run seed and step combined).

    Returns:
        ``(..., 3, H, W)`` uint8, same device.
    """
    _check_images(images)
    s = float(strength)
    if not 0.0 <= s <= 1.0:
        raise ValueError(f"strength: expected a value in [0, 1], got {strength!r}")
    if s == 0.0 or images.numel() == 0:
        return images
    draw = _draw_photometric(images.shape, s, seed)
    H, W = images.shape[-2:]
    n = math.prod(images.shape[:-3])
    flat = images.reshape(n, 3, H * W)
    x = flat.to(torch.float32).mul_(1.0 / 255.0)
    inside = (flat.amax(dim=1, keepdim=True) > 0).to(torch.float32)  # (n, 1, HW) image circle
    area = inside.sum(-1, keepdim=True).clamp_min(1.0)
    mean = x.sum((1, 2), keepdim=True) / (3.0 * area)  # grey level of the circle (border is 0)
    A, offset = colour_matrix(draw, mean)
    dev = images.device
    x = torch.baddbmm(offset.to(dev), A.to(dev), x)  # balance, saturation, contrast, brightness
    x = x.clamp_(0.0, 1.0).pow_(draw["gamma"].to(dev))
    x = x.addcmul_(draw["noise"].to(dev), draw["noise_std"].to(dev)).mul_(inside)
    out = x.clamp_(0.0, 1.0).mul_(255.0).round_().to(torch.uint8)
    return out.reshape(images.shape)


def _draw_photometric(
    shape: tuple[int, ...] | torch.Size, s: float, seed: int
) -> dict[str, Tensor]:
    """The random draws of :func:`photometric_augment` for ``n`` images of ``H x W``: per image
    ``brightness, contrast, saturation, gamma, noise_std (n, 1, 1)``, ``balance (n, 3)`` and the
    noise ``(n, 1, H * W)`` (one value per pixel, shared by the channels: luminance noise)."""
    gen = torch.Generator().manual_seed(int(seed) & (2**63 - 1))
    n, HW = math.prod(shape[:-3]), shape[-2] * shape[-1]
    one = (n, 1, 1)
    saturation = torch.exp(_uniform(gen, one, 0.6 * s))
    return {
        "brightness": torch.exp(_uniform(gen, one, 0.4 * s)),
        "contrast": torch.exp(_uniform(gen, one, 0.4 * s)),
        "balance": torch.exp(_uniform(gen, (n, 3), 0.15 * s)),
        "saturation": torch.where(torch.rand(one, generator=gen) < 0.1 * s, 0.0, saturation),
        "gamma": torch.exp(_uniform(gen, one, 0.3 * s)),
        "noise_std": torch.rand(one, generator=gen) * (6.0 * s / 255.0),
        "noise": torch.randn((n, 1, HW), generator=gen, dtype=torch.float32),
    }


def colour_matrix(draw: dict[str, Tensor], mean: Tensor) -> tuple[Tensor, Tensor]:
    """The linear part of the photometric change, ``x -> A x + offset`` per image.

    White balance ``diag(b)``, then saturation ``S = sat I + (1 - sat) 11^T / 3`` (toward the
    pixel's grey level), then contrast ``c`` about the image's mean grey ``m`` and brightness
    ``g``: ``g (m + c (S diag(b) x - m))``, i.e. ``A = g c S diag(b)``, ``offset = g (1 - c) m``.

    Args:
        draw: the draws of ``_draw_photometric``; mean: ``(n, 1, 1)`` mean grey of the input.

    Returns:
        ``A (n, 3, 3)`` and ``offset (n, 1, 1)``.
    """
    sat = draw["saturation"]
    S = sat * torch.eye(3) + (1.0 - sat) / 3.0
    gain = draw["brightness"] * draw["contrast"]
    A = gain * S * draw["balance"][:, None, :]  # S @ diag(b): scales the columns
    offset = draw["brightness"] * (1.0 - draw["contrast"]) * mean
    return A, offset


def shuffle_channels(images: Tensor, p: float, seed: int) -> Tensor:
    """With probability ``p`` per image, a uniformly drawn permutation of its RGB channels.

    Args:
        images: ``(..., 3, H, W)`` uint8; every leading index is one image, drawn independently.
        p: probability in [0, 1] that an image is permuted (the identity is one of the six
            permutations, so ``p = 1`` still leaves 1/6 of the images as they are).
        seed: seeds the draw.

    Returns:
        ``(..., 3, H, W)`` uint8, same device; the black image border stays black.
    """
    _check_images(images)
    p = _probability("p", p)
    if p == 0.0 or images.numel() == 0:
        return images
    gen = torch.Generator().manual_seed(int(seed) & (2**63 - 1))
    lead = tuple(images.shape[:-3])
    n = math.prod(lead)
    perms = torch.argsort(torch.rand((n, 3), generator=gen), dim=-1)
    keep = torch.rand(n, generator=gen) >= p
    perms = torch.where(keep[:, None], torch.arange(3).expand(n, 3), perms)
    flat = images.reshape(n, 3, *images.shape[-2:])
    index = perms.to(images.device)[:, :, None, None].expand_as(flat)
    return torch.gather(flat, 1, index).reshape(images.shape)


def cutout(
    images: Tensor, p: float, seed: int, sides: tuple[float, float] = (1 / 12, 1 / 3)
) -> Tensor:
    """With probability ``p`` per image, one axis-aligned rectangle of a flat random colour.

    Args:
        images: ``(..., 3, H, W)`` uint8; every leading index is one image, drawn independently.
        p: probability in [0, 1] that an image gets a rectangle.
        seed: seeds the draw.
        sides: range of the rectangle's width and height as fractions of the image's (each
            drawn uniformly); its position is uniform over the placements that fit.

    Returns:
        ``(..., 3, H, W)`` uint8, same device; pixels outside the image circle (black in the
        input) stay black.
    """
    _check_images(images)
    p = _probability("p", p)
    lo, hi = (float(v) for v in sides)
    if not 0.0 < lo <= hi <= 1.0:
        raise ValueError(f"sides: expected 0 < lo <= hi <= 1, got {sides!r}")
    if p == 0.0 or images.numel() == 0:
        return images
    gen = torch.Generator().manual_seed(int(seed) & (2**63 - 1))
    H, W = images.shape[-2:]
    lead = tuple(images.shape[:-3])
    n = math.prod(lead)
    on = torch.rand(n, generator=gen) < p
    size = lo + (hi - lo) * torch.rand((n, 2), generator=gen)  # (w, h) fractions
    w = (size[:, 0] * W).round().clamp(1, W)
    h = (size[:, 1] * H).round().clamp(1, H)
    x0 = (torch.rand(n, generator=gen) * (W - w + 1)).floor()
    y0 = (torch.rand(n, generator=gen) * (H - h + 1)).floor()
    colour = torch.randint(0, 256, (n, 3), generator=gen, dtype=torch.uint8)
    dev = images.device
    xs = torch.arange(W, device=dev)
    ys = torch.arange(H, device=dev)
    x0, y0, w, h = x0.to(dev), y0.to(dev), w.to(dev), h.to(dev)
    in_x = (xs >= x0[:, None]) & (xs < (x0 + w)[:, None])  # (n, W)
    in_y = (ys >= y0[:, None]) & (ys < (y0 + h)[:, None])  # (n, H)
    flat = images.reshape(n, 3, H, W)
    circle = flat.amax(dim=1, keepdim=True) > 0  # (n, 1, H, W) the image circle
    box = in_y[:, None, :, None] & in_x[:, None, None, :] & on.to(dev)[:, None, None, None]
    out = torch.where(box & circle, colour.to(dev)[:, :, None, None], flat)
    return out.reshape(images.shape)


def augment_images(
    images: Tensor,
    seed: int,
    photometric: float = 0.0,
    channel_shuffle: float = 0.0,
    cutout_p: float = 0.0,
) -> Tensor:
    """The training pipeline's image augmentation: photometric changes, then channel shuffling,
    then cutout, each seeded from ``seed`` (a pure function of it; 0 turns a step off)."""
    if photometric:
        images = photometric_augment(images, photometric, seed)
    if channel_shuffle:
        images = shuffle_channels(images, channel_shuffle, seed + 1)
    if cutout_p:
        images = cutout(images, cutout_p, seed + 2)
    return images
