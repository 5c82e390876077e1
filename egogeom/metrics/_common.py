"""Shared validation and reduction for the metric functions."""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch import Tensor

from egogeom._checks import as_tensor, check_finite, check_floating, check_trailing
from egogeom.frames.floor import resolve_up

Reduction = Literal["mean", "none"]

M_TO_MM = 1000.0
M_TO_CM = 100.0


def check_reduction(reduction: str) -> None:
    if reduction not in ("mean", "none"):
        raise ValueError(f"reduction: expected 'mean' or 'none', got {reduction!r}")


def check_joints(name: str, joints: object, *, validate: bool = True) -> Tensor:
    """Validates a non-empty ``(..., J, 3)`` floating tensor (``validate`` adds a NaN/inf check).

    Empty input raises: a mean over no joints or no frames is undefined (it would be NaN).
    """
    if not isinstance(joints, Tensor):
        joints = as_tensor(name, joints)
    check_floating(name, joints)
    check_trailing(name, joints, (None, 3))
    if joints.numel() == 0:
        raise ValueError(
            f"{name}: empty (shape {tuple(joints.shape)}): a metric needs at least one frame "
            "and one joint"
        )
    if validate:
        check_finite(name, joints)
    return joints


def check_scalar(name: str, value: object) -> float:
    """A finite real number, as float (NaN, inf, bool, str and None raise naming ``name``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        if not (isinstance(value, Tensor) and value.numel() == 1):
            raise TypeError(f"{name}: expected a real number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: expected a finite number, got {v}")
    return v


def check_pair(pred: object, gt: object, *, validate: bool = True) -> tuple[Tensor, Tensor]:
    """Validates prediction and ground truth: same shape ``(..., J, 3)``, dtype, device."""
    pred = check_joints("pred", pred, validate=validate)
    gt = check_joints("gt", gt, validate=validate)
    if pred.shape != gt.shape:
        raise ValueError(
            f"pred and gt: expected the same shape, got {tuple(pred.shape)} and {tuple(gt.shape)}"
        )
    if pred.device != gt.device:
        raise ValueError(f"pred and gt: expected one device, got {pred.device} and {gt.device}")
    if pred.dtype != gt.dtype:
        gt = gt.to(pred.dtype)
    return pred, gt


def check_frames(name: str, joints: Tensor, needed: int, metric: str) -> None:
    """Temporal metrics need ``needed`` frames on the time axis ``-3``."""
    if joints.ndim < 3:
        raise ValueError(
            f"{name}: {metric} needs a time axis, expected shape (..., T, J, 3), "
            f"got {tuple(joints.shape)}"
        )
    if joints.shape[-3] < needed:
        raise ValueError(
            f"{name}: {metric} needs at least {needed} frames (T), got T = {joints.shape[-3]}"
        )


def check_fps(fps: float) -> float:
    fps = check_scalar("fps", fps)
    if not fps > 0:
        raise ValueError(f"fps: expected a positive finite number, got {fps}")
    return fps


def up_vector(up: str | Tensor | object, dtype: torch.dtype, device: torch.device) -> Tensor:
    """The unit "up" direction ``(3,)`` (:func:`egogeom.frames.resolve_up`), one vector only."""
    u = resolve_up(up, dtype, device)  # type: ignore[arg-type]
    if u.ndim != 1:
        raise ValueError(f"up: expected one 3-vector, got shape {tuple(u.shape)}")
    return u


def signed_height(joints: Tensor, up: str | Tensor = "y", floor_height: float = 0.0) -> Tensor:
    """Signed distance of points above the floor plane ``p . up = floor_height``.

    Args:
        joints: ``(..., J, 3)`` positions in metres.
        up: the floor normal (``"y"``, ``"z"`` or a 3-vector).
        floor_height: the plane's offset along ``up``, metres.

    Returns:
        ``(..., J)`` heights in metres, negative below the floor.
    """
    u = up_vector(up, joints.dtype, joints.device)
    return joints @ u - check_scalar("floor_height", floor_height)


def horizontal(v: Tensor, up: str | Tensor = "y") -> Tensor:
    """Removes the component along ``up``: ``(..., 3) -> (..., 3)``."""
    u = up_vector(up, v.dtype, v.device)
    return v - (v @ u).unsqueeze(-1) * u
