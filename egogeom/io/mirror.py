"""The left-right mirror image of a dataset item: the exact flip augmentation for any lens.

Mirroring the whole scene through the plane ``x = 0`` of every frame at once (the world and each
camera, ``M = diag(-1, 1, 1)``) maps a camera to the camera of its mirrored image
(:meth:`egogeom.cameras.CameraModel.mirrored`), a pose ``T`` to ``M T M`` (still a rotation,
det +1), a point ``X`` to ``M X``, and swaps left and right joints. Every relation of the item
then still holds: ``joints_cam = inv(T_world_cam) joints_world`` and the cameras' projection of
``joints_cam`` is the flipped image's ``joints_2d``. Mirrored, a head-mounted rig's right view is
what its left camera would see of the mirrored body, so a monocular left-camera model can train
on both views (``egogeom_models``: ``DataConfig.mirror_right``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor

from egogeom.cameras.base import CameraModel
from egogeom.skeleton import JointSet, get_joint_set, mirror_joints

__all__ = ["mirror_item", "mirror_pose"]

_POINTS = ("joints_world", "joints_cam")
_POSES = (
    "T_world_cam",
    "T_world_middle",
    "T_world_cam_tracked",
    "T_world_middle_tracked",
    "T_middle_cam",
)
_PASSTHROUGH = ("sequence", "action", "frames")
_OTHER = ("joints_2d", "masks", "cameras", "images")


def mirror_pose(T: Tensor) -> Tensor:
    """``(..., 4, 4)`` -> ``M T M`` with ``M = diag(-1, 1, 1, 1)``: the pose between two frames
    that are both mirrored through their ``x = 0`` planes."""
    sign = torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=T.dtype, device=T.device)
    return T * sign[:, None] * sign


def mirror_item(item: Mapping[str, Any], joints: JointSet | str) -> dict[str, Any]:
    """The :class:`~egogeom.io.FrameDataset` item of the mirrored scene (module docstring).

    Args:
        item: an item (or a collated batch) with any of ``joints_world (..., J, 3)``,
            ``joints_cam``, ``joints_2d (..., J, 2)``, ``masks (..., J)``, the poses
            ``T_* (..., 4, 4)``, ``cameras`` and ``images (..., 3, H, W)``.
        joints: the joint set of the item's joints (its left/right pairs are swapped).

    Raises:
        ValueError: for a key it does not know how to mirror (nothing is passed on unmirrored).
    """
    js = get_joint_set(joints)
    unknown = set(item) - {*_POINTS, *_POSES, *_PASSTHROUGH, *_OTHER}
    if unknown:
        raise ValueError(f"mirror_item: no mirror rule for {sorted(unknown)}")
    idx = list(js.mirror)
    out: dict[str, Any] = {k: item[k] for k in _PASSTHROUGH if k in item}
    for k in _POINTS:
        if k in item:
            out[k] = mirror_joints(item[k], js, "x")
    for k in _POSES:
        if k in item:
            out[k] = mirror_pose(item[k])
    if "masks" in item:
        out["masks"] = item["masks"][..., idx]
    cams = item.get("cameras")
    if cams is not None:
        if not isinstance(cams, CameraModel):
            raise ValueError(f"cameras: expected an egogeom camera, got {type(cams).__name__}")
        out["cameras"] = cams.mirrored()
    if "joints_2d" in item:
        if cams is None:
            raise ValueError("mirror_item: joints_2d needs the cameras (their image width)")
        uv = item["joints_2d"][..., idx, :]
        out["joints_2d"] = torch.stack([(cams.width - 1) - uv[..., 0], uv[..., 1]], -1)
    if "images" in item:
        out["images"] = item["images"].flip(-1)
    return out
