"""Numerically safe elementary functions shared by the core (finite values and gradients)."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["safe_sqrt", "safe_norm"]


def safe_sqrt(x: Tensor, ok: Tensor) -> Tensor:
    """``sqrt(x)`` where ``ok`` (``x > 0`` there), 0 elsewhere, with finite gradients everywhere.

    The "double where": the masked-out entries never reach ``sqrt``, so their gradient is exactly
    zero instead of NaN.
    """
    return torch.where(ok, torch.sqrt(torch.where(ok, x, torch.ones_like(x))), torch.zeros_like(x))


def safe_norm(v: Tensor, dim: int = -1, keepdim: bool = False) -> Tensor:
    """Euclidean norm over ``dim``; 0 with a zero (not NaN) gradient at the zero vector."""
    sq = (v * v).sum(dim, keepdim=keepdim)
    return safe_sqrt(sq, sq > 0)
