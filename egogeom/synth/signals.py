"""Per-frame signal helpers of the motion stages: smooth noise, smoothing, soft limits, ramps.

Every function works along axis 0 (time) of a tensor or returns one; all are deterministic given
their inputs (the noise given its ``numpy.random.Generator``).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

__all__ = ["smooth_noise", "gauss_smooth", "soft_clip", "smoothstep"]


def smooth_noise(
    rng: np.random.Generator, n: int, fps: float, timescale: float = 0.8, dims: int = 1
) -> Tensor:
    """(n, dims) float64 stationary Gaussian noise of unit variance, low-passed.

    White noise convolved with a Gaussian kernel of standard deviation ``timescale`` seconds
    and divided by the kernel's L2 norm, so every sample has variance exactly 1.
    """
    sigma = max(timescale * fps, 1e-3)
    half = int(math.ceil(3.0 * sigma))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k /= np.sqrt((k * k).sum())
    white = rng.standard_normal((n + 2 * half, dims))
    out = np.stack([np.convolve(white[:, d], k, mode="valid") for d in range(dims)], axis=-1)
    return torch.from_numpy(out[:n])


def gauss_smooth(x: Tensor, sigma: float) -> Tensor:
    """Gaussian smoothing along axis 0 with edge replication; sigma in samples."""
    if sigma <= 0 or x.shape[0] < 2:
        return x
    half = int(math.ceil(3 * sigma))
    k = torch.exp(-0.5 * (torch.arange(-half, half + 1, dtype=x.dtype) / sigma) ** 2)
    k = k / k.sum()
    pad = torch.cat([x[:1].expand(half), x, x[-1:].expand(half)])
    return torch.nn.functional.conv1d(pad[None, None], k[None, None])[0, 0]


def soft_clip(x: Tensor, lo: float, hi: float, softness: float) -> Tensor:
    """Identity well inside [lo, hi], smooth saturation at the ends (softplus of width softness)."""
    sp = torch.nn.functional.softplus
    return lo + softness * (sp((x - lo) / softness) - sp((x - hi) / softness))


def smoothstep(x: Tensor) -> Tensor:
    x = x.clamp(0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)
