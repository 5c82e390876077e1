"""Which rig frame a model works in: L (left camera), M (the device frame) or F (floor), and the
transforms between that frame and the cameras, from the **tracked** device pose.

A model that refines or fuses predictions in a frame X takes the left camera's points ``p_L``,
maps them with ``T_X_L`` and maps its output back with ``inv(T_X_L)``:

* ``"L"``: ``T_L_L = I``;
* ``"M"``: ``T_M_L = T_middle_cam[left]`` (fixed rig extrinsics; M is the device frame);
* ``"F"``: ``T_F_L = inv(floor_frame(T_world_M)) @ T_world_M @ T_middle_cam[left]``.

Each choice also has a **conditioning pose**, the transform of the other frame seen from X, which
a model may take as input (the rows ``L+`` / ``F+`` of the monocular ablation): ``T_L_F`` in L,
``T_M_F`` in M and ``T_F_L`` in F (the camera's height, pitch and roll above the floor).

Everything here is differentiable and batched over leading dimensions ``(...)``.
"""

from __future__ import annotations

from typing import Literal, get_args

import torch
from torch import Tensor

from egogeom import se3
from egogeom._checks import check_trailing
from egogeom.frames.floor import UpLike, floor_frame

__all__ = [
    "RigFrame",
    "RIG_FRAMES",
    "check_rig_frame",
    "tracked_left",
    "T_frame_left",
    "frame_to_views",
]

RigFrame = Literal["L", "M", "F"]
#: The frames a model may work in, in the order the tables list them.
RIG_FRAMES: tuple[str, ...] = get_args(RigFrame)


def check_rig_frame(name: str, value: object, allowed: tuple[str, ...] = RIG_FRAMES) -> str:
    """Returns ``value`` when it is one of ``allowed``, else raises a ValueError naming ``name``."""
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name}: expected one of {allowed}, got {value!r}")
    return value


def tracked_left(T_world_middle: Tensor, T_middle_left: Tensor) -> Tensor:
    """``(..., 4, 4)`` pose of the left camera: ``T_world_middle @ T_middle_left``.

    Args:
        T_world_middle: ``(..., 4, 4)`` tracked pose of M (the device).
        T_middle_left: ``(..., 4, 4)`` rig extrinsics of the left camera.
    """
    check_trailing("T_world_middle", T_world_middle, (4, 4))
    check_trailing("T_middle_left", T_middle_left, (4, 4))
    return se3.compose(T_world_middle, T_middle_left.to(T_world_middle.dtype))


def T_frame_left(
    frame: RigFrame,
    T_world_middle: Tensor,
    T_middle_left: Tensor,
    up: UpLike = "y",
    floor_height: float = 0.0,
) -> tuple[Tensor, Tensor]:
    """``(T_X_L, T_cond)``: the transform from L to ``frame`` and its conditioning pose.

    Args:
        frame: ``"L"``, ``"M"`` or ``"F"``.
        T_world_middle: ``(..., 4, 4)`` tracked pose of M.
        T_middle_left: ``(..., 4, 4)`` the rig's ``T_middle_cam`` of the left camera.
        up, floor_height: define F (:func:`egogeom.frames.floor_frame`).

    Returns:
        ``T_X_L (..., 4, 4)`` and the conditioning pose ``(..., 4, 4)``: ``T_L_F`` for L,
        ``T_M_F`` for M, ``T_F_L`` for F. Invert ``T_X_L`` with :func:`egogeom.se3.inverse` to
        return to L.
    """
    check_rig_frame("frame", frame)
    T_world_left = tracked_left(T_world_middle, T_middle_left)
    T_world_floor = floor_frame(T_world_middle, up, floor_height, check=False)
    T_floor_world = se3.inverse(T_world_floor)
    T_floor_left = se3.compose(T_floor_world, T_world_left)
    if frame == "L":
        eye = torch.eye(4, dtype=T_world_left.dtype, device=T_world_left.device)
        return eye.expand_as(T_world_left), se3.inverse(T_floor_left)
    if frame == "M":
        T_floor_middle = se3.compose(T_floor_world, T_world_middle)
        T_ml = T_middle_left.to(T_world_left.dtype).expand_as(T_world_left)
        return T_ml, se3.inverse(T_floor_middle)
    return T_floor_left, T_floor_left


def frame_to_views(T_X_L: Tensor, T_middle_cams: Tensor) -> Tensor:
    """``(..., V, 4, 4)`` transforms from frame X to each view's camera.

    ``T_cam_X[v] = inv(T_middle_cam[v]) @ T_middle_cam[L] @ inv(T_X_L)`` (view 0 is L).

    Args:
        T_X_L: ``(..., 4, 4)`` from :func:`T_frame_left`.
        T_middle_cams: ``(..., V, 4, 4)`` rig extrinsics, view 0 the left camera.
    """
    check_trailing("T_X_L", T_X_L, (4, 4))
    check_trailing("T_middle_cams", T_middle_cams, (None, 4, 4))
    T_mc = T_middle_cams.to(T_X_L.dtype)
    T_cam_L = se3.compose(se3.inverse(T_mc), T_mc[..., :1, :, :])  # (..., V, 4, 4)
    return se3.compose(T_cam_L, se3.inverse(T_X_L)[..., None, :, :])
