"""Geometry outside autocast.

Under ``torch.autocast`` matrix products (``@``, ``einsum``, ``linear``) run in float16 or
bfloat16 whatever their inputs are: the rigid transforms of :mod:`egogeom.se3` (``points @
R^T``), the token-centre expectation of :func:`egogeom.keypoints.unproject_cells`. Elementwise
ops run in their inputs' dtype, so a network's bfloat16 heatmaps would carry their rounding
(8 mantissa bits) through the soft-argmax and the camera model; in bfloat16 a point 1.5 m away
moves by up to ~3 mm. The models therefore cast the networks' outputs to their parameters'
dtype and run the geometry inside :func:`full_precision`: only the networks (trunks, heads,
MLPs, transformers) run in reduced precision.
"""

from __future__ import annotations

import contextlib

import torch

__all__ = ["full_precision"]


def full_precision(device: torch.device | str) -> contextlib.AbstractContextManager[object]:
    """A context with autocast disabled on ``device``'s type where it is enabled (else a no-op,
    so code outside autocast runs exactly as without it). Ops inside run in their inputs' dtypes:
    cast reduced-precision network outputs up before the geometry."""
    kind = torch.device(device).type
    if torch.amp.is_autocast_available(kind) and torch.is_autocast_enabled(kind):
        return torch.autocast(kind, enabled=False)
    return contextlib.nullcontext()
