"""Floor metrics on poses ``(..., J, 3)``: non-penetration percentage (NPP), mean penetration (MPE).

The floor is the plane ``p . up = floor_height`` (world y-up, floor y = 0 by default; pass
``up="z"`` for z-up data). Signed height ``s = p . up - floor_height`` is negative below it.
"""

from __future__ import annotations

import torch
from torch import Tensor

from egogeom.metrics._common import M_TO_MM, Reduction, check_joints, check_reduction, signed_height

__all__ = ["signed_height", "npp", "mpe", "penetration"]


def npp(
    joints: Tensor,
    *,
    up: str | Tensor = "y",
    floor_height: float = 0.0,
    reduction: Reduction = "mean",
    validate: bool = True,
) -> Tensor:
    """Non-penetration percentage: share of frames in which no joint is below the floor, in %.

    Args:
        joints: ``(..., J, 3)`` in metres; each ``(J, 3)`` slice is one frame.
        reduction: ``"mean"`` (scalar in [0, 100]) or ``"none"``: ``(...,)`` of 0 or 100.
    """
    check_reduction(reduction)
    joints = check_joints("joints", joints, validate=validate)
    ok = (signed_height(joints, up, floor_height) >= 0).all(-1).to(joints.dtype) * 100.0
    return ok.mean() if reduction == "mean" else ok


def penetration(joints: Tensor, *, up: str | Tensor = "y", floor_height: float = 0.0) -> Tensor:
    """Penetration depth ``max(-s, 0)`` per joint in metres, ``(..., J, 3) -> (..., J)``."""
    return torch.relu(-signed_height(joints, up, floor_height))


def mpe(
    joints: Tensor,
    *,
    up: str | Tensor = "y",
    floor_height: float = 0.0,
    reduction: Reduction = "mean",
    validate: bool = True,
) -> Tensor:
    """Mean penetration error (HuMoR), in mm: mean depth ``-s`` over samples below the floor.

    0 when no joint penetrates.

    Args:
        joints: ``(..., J, 3)`` in metres.
        reduction: ``"mean"`` or ``"none"``: ``(..., J)`` depths in mm (0 above the floor).
    """
    check_reduction(reduction)
    joints = check_joints("joints", joints, validate=validate)
    s = signed_height(joints, up, floor_height)
    depth = torch.relu(-s) * M_TO_MM
    if reduction == "none":
        return depth
    count = (s < 0).sum()
    return depth.sum() / count.clamp_min(1).to(depth.dtype)
