"""A head-mounted stereo rig as one object: extrinsics, cameras, the floor, and what M is."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import torch
from torch import Tensor

from egogeom import se3
from egogeom._checks import as_tensor, check_trailing
from egogeom.frames.floor import UpLike, floor_frame, middle_frame, resolve_up
from egogeom.frames.history import AlignedHistory, align_to_latest_floor, floor_camera_transforms

__all__ = ["EgoRig"]


def _rigid_tensor(name: str, value: Any) -> Tensor:
    T = as_tensor(name, value)
    check_trailing(name, T, (4, 4))
    return se3.check_rigid(name, T)


@dataclasses.dataclass(frozen=True, eq=False)
class EgoRig:
    """A head-mounted stereo rig: extrinsics of both cameras in the device frame, cameras, floor.

    Every method is a thin wrapper over the pure functions of this module.

    Attributes:
        T_device_left: ``(4, 4)`` (or ``(..., 4, 4)``) pose of the left camera in the device frame.
        T_device_right: same for the right camera.
        cameras: ``(left, right)`` :class:`egogeom.cameras.CameraModel` or None.
        up: world up (``"y"``, ``"z"``, ... or a 3-vector); floor_height: floor plane along up;
        offset: the reference code's ``y_offset`` (see :func:`floor_frame`).
        device_is_middle: M is the device frame itself (the FRAME layout: its extrinsics are
            ``T_middle_cam``, and every model takes the tracked device pose as M); False: M is the
            middle frame of the two cameras (:func:`middle_frame`). The two agree for a rig
            symmetric about the device frame.
    """

    T_device_left: Tensor
    T_device_right: Tensor
    cameras: tuple[Any, Any] | None = None
    up: UpLike = "y"
    floor_height: float = 0.0
    offset: float = 0.0
    device_is_middle: bool = False

    def __post_init__(self) -> None:
        left = _rigid_tensor("EgoRig.T_device_left", self.T_device_left)
        right = _rigid_tensor("EgoRig.T_device_right", self.T_device_right).to(left.dtype)
        object.__setattr__(self, "T_device_left", left)
        object.__setattr__(self, "T_device_right", right)
        if self.cameras is not None:
            from egogeom.cameras.base import CameraModel

            cams = tuple(self.cameras)
            if len(cams) != 2 or not all(isinstance(c, CameraModel) for c in cams):
                raise TypeError(
                    "EgoRig.cameras: expected a (left, right) tuple of CameraModel or None"
                )
            object.__setattr__(self, "cameras", cams)
        if not isinstance(self.up, str):
            object.__setattr__(self, "up", tuple(float(v) for v in resolve_up(self.up).tolist()))
        else:
            resolve_up(self.up)
        for n in ("floor_height", "offset"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"EgoRig.{n}: expected a finite number, got {v!r}")
            object.__setattr__(self, n, float(v))
        object.__setattr__(self, "device_is_middle", bool(self.device_is_middle))

    # -- transforms
    @property
    def T_device_cams(self) -> Tensor:
        """``(..., 2, 4, 4)`` left and right extrinsics stacked."""
        return torch.stack(torch.broadcast_tensors(self.T_device_left, self.T_device_right), -3)

    @property
    def T_device_middle(self) -> Tensor:
        """``(..., 4, 4)`` M in the device frame: ``T_world_middle = T_world_device @ this``."""
        if self.device_is_middle:
            eye = torch.eye(4, dtype=self.T_device_left.dtype, device=self.T_device_left.device)
            return eye.expand_as(self.T_device_left)
        return middle_frame(self.T_device_left, self.T_device_right, check=False)

    def _pose(self, T_world_device: Tensor) -> Tensor:
        return se3.check_rigid("T_world_device", T_world_device).to(self.T_device_left.dtype)

    def camera_poses(self, T_world_device: Tensor) -> tuple[Tensor, Tensor]:
        """``(T_world_left, T_world_right)``, each ``(..., 4, 4)``, for a ``(..., 4, 4)`` pose."""
        T = self._pose(T_world_device)
        return T @ self.T_device_left, T @ self.T_device_right

    def T_world_middle(self, T_world_device: Tensor) -> Tensor:
        """``(..., 4, 4)`` pose of M."""
        return self._pose(T_world_device) @ self.T_device_middle

    def T_world_floor(self, T_world_device: Tensor) -> Tensor:
        """``(..., 4, 4)`` pose of F."""
        return floor_frame(
            self.T_world_middle(T_world_device),
            self.up,
            self.floor_height,
            self.offset,
            check=False,
        )

    def T_floor_camera(self, T_world_device: Tensor) -> Tensor:
        """``(..., 2, 4, 4)`` ``T_F_L`` and ``T_F_R`` (F of the same step)."""
        left, right = self.camera_poses(T_world_device)
        T_world_floor = self.T_world_floor(T_world_device)
        return floor_camera_transforms(T_world_floor, torch.stack([left, right], -3))

    def align_history(
        self, points_cam: Tensor, T_world_device: Tensor, *, check: bool = True
    ) -> AlignedHistory:
        """:func:`align_to_latest_floor` with this rig.

        ``points_cam: (..., T, 2, J, 3)``, ``T_world_device: (..., T, 4, 4)``.
        """
        return align_to_latest_floor(
            points_cam,
            T_world_device.to(self.T_device_left.dtype)
            if isinstance(T_world_device, Tensor)
            else T_world_device,
            self.T_device_cams,
            T_device_middle=self.T_device_middle,
            up=self.up,
            floor_height=self.floor_height,
            offset=self.offset,
            check=check,
        )

    # -- serialisation
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (cameras through their own ``to_dict``)."""
        return {
            "T_device_left": self.T_device_left.detach().cpu().tolist(),
            "T_device_right": self.T_device_right.detach().cpu().tolist(),
            "cameras": None if self.cameras is None else [c.to_dict() for c in self.cameras],
            "up": self.up if isinstance(self.up, str) else list(self.up),
            "floor_height": self.floor_height,
            "offset": self.offset,
            "device_is_middle": self.device_is_middle,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], dtype: torch.dtype | None = None) -> EgoRig:
        """Inverse of :meth:`to_dict`."""
        if not isinstance(data, dict):
            raise TypeError(f"EgoRig.from_dict: expected a dict, got {type(data).__name__}")
        missing = [k for k in ("T_device_left", "T_device_right") if k not in data]
        if missing:
            raise ValueError(f"EgoRig.from_dict: missing keys {missing}")
        dtype = dtype or torch.get_default_dtype()
        cams = data.get("cameras")
        if cams is not None:
            from egogeom.cameras.base import camera_from_dict

            cams = tuple(camera_from_dict(c) for c in cams)
            cams = tuple(c.to(dtype) for c in cams)
        up = data.get("up", "y")
        return cls(
            T_device_left=torch.as_tensor(data["T_device_left"], dtype=dtype),
            T_device_right=torch.as_tensor(data["T_device_right"], dtype=dtype),
            cameras=cams,
            up=up if isinstance(up, str) else tuple(up),
            floor_height=float(data.get("floor_height", 0.0)),
            offset=float(data.get("offset", 0.0)),
            device_is_middle=bool(data.get("device_is_middle", False)),
        )

    @classmethod
    def from_meta(
        cls, meta: Any, *, cameras: bool = True, dtype: torch.dtype | None = None, **kwargs: Any
    ) -> EgoRig:
        """The rig of a sequence as the dataset reader parsed it (no file is read here).

        Args:
            meta: an :class:`egogeom.io.SequenceMeta` (any object with ``T_middle_cam`` and
                ``intrinsics`` dicts keyed ``egocam_left`` / ``egocam_right``; each intrinsics
                entry has ``camera(dtype)``).
            cameras: also build the two calibrated cameras.
            dtype: of every tensor (default: torch's default dtype).
            kwargs: further fields (``up``, ``floor_height``, ``offset``).

        Returns:
            an :class:`EgoRig` whose M is the device frame (``device_is_middle=True``).
        """
        dtype = dtype or torch.get_default_dtype()
        views = ("egocam_left", "egocam_right")
        missing = [v for v in views if v not in getattr(meta, "T_middle_cam", {})]
        if missing:
            raise ValueError(f"EgoRig.from_meta: meta.T_middle_cam lacks {missing}")
        poses = [torch.as_tensor(meta.T_middle_cam[v], dtype=dtype) for v in views]
        cams = None
        if cameras:
            left, right = (meta.intrinsics[v].camera(dtype) for v in views)
            cams = (left, right)
        kwargs.setdefault("device_is_middle", True)
        return cls(T_device_left=poses[0], T_device_right=poses[1], cameras=cams, **kwargs)
