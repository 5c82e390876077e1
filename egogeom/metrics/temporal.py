"""Temporal metrics on motions ``(..., T, J, 3)``: jitter, jerk and foot sliding.

The time axis is dim ``-3``; leading dims are independent sequences. These functions never
look across leading dims, so a batch of tracks must not be concatenated along T (the
:class:`~egogeom.metrics.Evaluator` splits tracks at sequence/action boundaries and gaps).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from egogeom.metrics._common import (
    M_TO_CM,
    M_TO_MM,
    Reduction,
    check_fps,
    check_frames,
    check_joints,
    check_reduction,
    horizontal,
    signed_height,
)
from egogeom.skeleton import FRAME69, MO2CAP2, UNREALEGO16, JointSet, get_joint_set

__all__ = ["jitter", "jerk", "foot_contact", "foot_sliding", "resolve_feet"]

_DEFAULT_SETS = {len(s): s for s in (MO2CAP2, UNREALEGO16, FRAME69)}


def jitter(joints: Tensor, *, reduction: Reduction = "mean", validate: bool = True) -> Tensor:
    """Jitter: norm of the second difference ``p[t+1] - 2 p[t] + p[t-1]`` (per frame^2), in mm.

    Args:
        joints: ``(..., T, J, 3)`` in metres, T >= 3.
        reduction: ``"mean"`` over time, joints and leading dims, or ``"none"``: ``(..., T-2, J)``
            (entry ``t`` is centred on frame ``t + 1``).

    It is 0 for any constant-velocity motion. Multiply by ``fps**2 / 1000`` for m/s^2.
    """
    check_reduction(reduction)
    joints = check_joints("joints", joints, validate=validate)
    check_frames("joints", joints, 3, "jitter")
    acc = joints[..., 2:, :, :] - 2 * joints[..., 1:-1, :, :] + joints[..., :-2, :, :]
    out = torch.linalg.vector_norm(acc, dim=-1) * M_TO_MM
    return out.mean() if reduction == "mean" else out


def jerk(
    joints: Tensor, fps: float, *, reduction: Reduction = "mean", validate: bool = True
) -> Tensor:
    """Jerk (AGRoL / HMD-Poser "jitter"): norm of the third difference times ``fps^3``, in m/s^3.

    ``|| p[t+2] - 3 p[t+1] + 3 p[t] - p[t-1] || * fps^3``. (AGRoL tables print it in 10^2 m/s^3.)

    Args:
        joints: ``(..., T, J, 3)`` in metres, T >= 4.
        fps: frames per second.
        reduction: ``"mean"`` or ``"none"``: ``(..., T-3, J)``.
    """
    check_reduction(reduction)
    fps = check_fps(fps)
    joints = check_joints("joints", joints, validate=validate)
    check_frames("joints", joints, 4, "jerk")
    d3 = (
        joints[..., 3:, :, :]
        - 3 * joints[..., 2:-1, :, :]
        + 3 * joints[..., 1:-2, :, :]
        - joints[..., :-3, :, :]
    )
    out = torch.linalg.vector_norm(d3, dim=-1) * fps**3
    return out.mean() if reduction == "mean" else out


def resolve_feet(
    num_joints: int, feet: Sequence[int] | None, jointset: JointSet | str | None
) -> tuple[int, ...]:
    """Foot joint indices: ``feet``, else ``jointset.feet``, else the predefined J-joint set's."""
    if feet is not None:
        idx = tuple(int(i) for i in feet)
        if not idx or any(not -num_joints <= i < num_joints for i in idx):
            raise ValueError(f"feet: expected joint indices in [0, {num_joints}), got {list(feet)}")
        return idx
    if jointset is not None:
        js = get_joint_set(jointset)
        if len(js) != num_joints:
            raise ValueError(
                f"jointset: {js.name!r} has {len(js)} joints but joints has J = {num_joints}"
            )
        return js.feet
    if num_joints not in _DEFAULT_SETS:
        raise ValueError(
            f"foot_sliding: no default joint set has J = {num_joints}; "
            "pass feet=[...] or jointset=..."
        )
    return _DEFAULT_SETS[num_joints].feet


def _sliding_terms(
    joints: Tensor,
    fps: float,
    feet: tuple[int, ...],
    up,
    floor_height: float,
    contact_threshold: float,
) -> tuple[Tensor, Tensor]:
    """Horizontal foot speed (cm/s) and contact mask, both ``(..., T-1, F)``."""
    idx = torch.as_tensor(feet, dtype=torch.long, device=joints.device)
    f = joints.index_select(-2, idx)  # (..., T, F, 3)
    h = signed_height(f, up, floor_height)  # (..., T, F)
    low = h < contact_threshold
    contact = low[..., 1:, :] & low[..., :-1, :]
    step = horizontal(f[..., 1:, :, :] - f[..., :-1, :, :], up)
    speed = torch.linalg.vector_norm(step, dim=-1) * (fps * M_TO_CM)
    return speed, contact


def foot_contact(
    joints: Tensor,
    *,
    feet: Sequence[int] | None = None,
    jointset: JointSet | str | None = None,
    up: str | Tensor = "y",
    floor_height: float = 0.0,
    contact_threshold: float = 0.05,
) -> Tensor:
    """Contact of each foot joint between frames t and t+1: height below the threshold in both.

    Returns:
        ``(..., T-1, F)`` booleans, ``F`` foot joints in the order of ``feet``.
    """
    joints = check_joints("joints", joints)
    check_frames("joints", joints, 2, "foot_contact")
    idx = resolve_feet(joints.shape[-2], feet, jointset)
    return _sliding_terms(joints, 1.0, idx, up, floor_height, contact_threshold)[1]


def foot_sliding(
    joints: Tensor,
    fps: float,
    *,
    feet: Sequence[int] | None = None,
    jointset: JointSet | str | None = None,
    up: str | Tensor = "y",
    floor_height: float = 0.0,
    contact_threshold: float = 0.05,
    reduction: Reduction = "mean",
    validate: bool = True,
) -> Tensor:
    """Foot sliding (GMD-style contact): mean horizontal speed of foot joints in contact, in cm/s.

    A foot joint (ankle, toe) is in contact between frames t and t+1 when its height above the
    floor is below ``contact_threshold`` (metres) in both; its horizontal displacement over that
    step times ``fps`` is its sliding speed.

    Args:
        joints: ``(..., T, J, 3)`` in metres, T >= 2.
        fps: frames per second.
        feet: foot joint indices; default: ``jointset.feet``, or the predefined set with J joints
            (Mo2Cap2 15, UnrealEgo 16, FRAME 69).
        up, floor_height: the floor plane.
        contact_threshold: contact height in metres (default 5 cm).
        reduction: ``"mean"``: mean over the contact samples (0 when there is none), or
            ``"none"``: ``(..., T-1, F)`` speeds with 0 where not in contact (see
            :func:`foot_contact` for the mask).
    """
    check_reduction(reduction)
    fps = check_fps(fps)
    joints = check_joints("joints", joints, validate=validate)
    check_frames("joints", joints, 2, "foot_sliding")
    if not contact_threshold > 0:
        raise ValueError(
            f"contact_threshold: expected a positive height in metres, got {contact_threshold}"
        )
    idx = resolve_feet(joints.shape[-2], feet, jointset)
    speed, contact = _sliding_terms(joints, fps, idx, up, floor_height, contact_threshold)
    masked = torch.where(contact, speed, torch.zeros_like(speed))
    if reduction == "none":
        return masked
    count = contact.sum()
    return masked.sum() / count.clamp_min(1).to(masked.dtype)
