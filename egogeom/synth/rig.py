"""The synthetic headset: a device frame M on the head and two body-facing fisheye cameras L, R.

Axes (all right-handed, all documented here once):

* **head frame H** (the humanoid's head link, as the DeepMimic humanoid defines its links):
  origin at the head sphere's centre, x forward (out of the face), y up, z to the wearer's
  right. ``T_world_head`` maps H to the y-up world.
* **camera frames L, R** (egogeom's camera convention): x right (image column), y down (image
  row), z forward along the optical axis. x points to the wearer's right, the optical axis looks
  forward and ``pitch`` down, so the body appears in the lower half of the image and the top of
  the image circle sees the room ahead.
* **device frame M** (the FRAME dataset's ``egocam_middle``): the exact average of L and R --
  origin halfway between the camera centres, rotation the geodesic midpoint of the two camera
  rotations. Its x axis is the wearer's right (horizontal when the head is level), z the
  pitched-down forward axis, y = z x x. So ``egogeom.frames.floor_frame`` (z_F = horizontal
  projection of x_M) gives z_F = the wearer's right, y_F = up and x_F = y_F x z_F = forward.

The cameras sit ``baseline / 2`` left/right of M along x_M and are toed out by ``toe_out``
(yawed about the head's vertical axis, left camera to the left: their x axes stay level), which
keeps M their exact midpoint.
M sits ``forward`` in front of and ``down`` below the head centre, just outside the head sphere
(the DeepMimic head sphere has radius 0.1025 m at scale 1).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import torch
from torch import Tensor

from egogeom import se3
from egogeom._checks import as_tensor, check_floating, check_trailing
from egogeom.cameras.base import CameraModel

__all__ = [
    "HeadsetRig",
    "default_rig",
    "device_extrinsics",
    "head_to_device",
    "fisheye_camera",
    "rotation_x",
    "rotation_y",
    "rotation_z",
]


def rotation_x(angle: float | Tensor, dtype: torch.dtype = torch.float64) -> Tensor:
    """``(..., 3, 3)`` rotation by ``angle`` (radians) about the x axis."""
    a = torch.as_tensor(angle, dtype=dtype)
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack(
        [torch.stack([o, z, z], -1), torch.stack([z, c, -s], -1), torch.stack([z, s, c], -1)], -2
    )


def rotation_y(angle: float | Tensor, dtype: torch.dtype = torch.float64) -> Tensor:
    """``(..., 3, 3)`` rotation by ``angle`` (radians) about the y axis."""
    a = torch.as_tensor(angle, dtype=dtype)
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack(
        [torch.stack([c, z, s], -1), torch.stack([z, o, z], -1), torch.stack([-s, z, c], -1)], -2
    )


def rotation_z(angle: float | Tensor, dtype: torch.dtype = torch.float64) -> Tensor:
    """``(..., 3, 3)`` rotation by ``angle`` (radians) about the z axis."""
    a = torch.as_tensor(angle, dtype=dtype)
    c, s, o, z = torch.cos(a), torch.sin(a), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack(
        [torch.stack([c, -s, z], -1), torch.stack([s, c, z], -1), torch.stack([z, z, o], -1)], -2
    )


def head_to_device(
    forward: float = 0.15,
    down: float = 0.04,
    pitch: float = math.radians(40.0),
    dtype: torch.dtype = torch.float64,
) -> Tensor:
    """``(4, 4)`` ``T_head_device``: M ``forward`` in front of and ``down`` below the head centre.

    M's rotation in the head frame (columns = M's axes in H): x_M = z_H (right),
    z_M = cos(pitch) x_H - sin(pitch) y_H (forward, pitched down), y_M = z_M x x_M.
    """
    c, s = math.cos(pitch), math.sin(pitch)
    x_m = torch.tensor([0.0, 0.0, 1.0], dtype=dtype)
    z_m = torch.tensor([c, -s, 0.0], dtype=dtype)
    y_m = torch.linalg.cross(z_m, x_m)
    rot = torch.stack([x_m, y_m, z_m], -1)
    return se3.from_Rt(rot, torch.tensor([forward, -down, 0.0], dtype=dtype))


def device_extrinsics(
    baseline: float = 0.08,
    toe_out: float = math.radians(10.0),
    pitch: float = math.radians(40.0),
    dtype: torch.dtype = torch.float64,
) -> tuple[Tensor, Tensor]:
    """``T_device_left, T_device_right`` ``(4, 4)``: cameras at x = -/+ baseline/2, toed out.

    Each camera is yawed outward by ``toe_out`` about the head's vertical axis (in M, whose z is
    pitched down by ``pitch``, that axis is (0, -cos pitch, -sin pitch)), so the cameras keep a
    level x axis (no roll), their optical axes keep the elevation ``-pitch``, and M is their
    exact average.
    """
    half = baseline / 2.0
    up_m = torch.tensor([0.0, -math.cos(pitch), -math.sin(pitch)], dtype=dtype)
    left = se3.from_Rt(se3.exp_so3(toe_out * up_m), torch.tensor([-half, 0.0, 0.0], dtype=dtype))
    right = se3.from_Rt(se3.exp_so3(-toe_out * up_m), torch.tensor([half, 0.0, 0.0], dtype=dtype))
    return left, right


def fisheye_camera(
    width: int,
    height: int | None = None,
    fov: float = math.radians(190.0),
    k: tuple[float, float, float, float] = (0.02, -0.004, 0.0, 0.0),
    dtype: torch.dtype = torch.float64,
) -> CameraModel:
    """A Kannala-Brandt fisheye whose ``fov`` image circle is inscribed in the image.

    Its ``theta_limit`` is ``fov / 2``: the model is valid (and ``valid_mask`` true) exactly
    inside the lens's image circle.

    The focal length puts the ray at ``fov / 2`` on the circle of radius min(W, H) / 2 around the
    image centre: f = r / d(fov / 2), d(t) = t (1 + k1 t^2 + k2 t^4 + k3 t^6 + k4 t^8).
    """
    from egogeom.cameras.kannala_brandt import KannalaBrandt

    height = width if height is None else height
    t = fov / 2.0
    d = t * (1 + k[0] * t**2 + k[1] * t**4 + k[2] * t**6 + k[3] * t**8)
    f = 0.5 * min(width, height) / d
    return KannalaBrandt(
        fx=torch.tensor(f, dtype=dtype),
        fy=torch.tensor(f, dtype=dtype),
        cx=torch.tensor((width - 1) / 2.0, dtype=dtype),
        cy=torch.tensor((height - 1) / 2.0, dtype=dtype),
        k=torch.tensor(k, dtype=dtype),
        skew=torch.tensor(0.0, dtype=dtype),
        width=width,
        height=height,
        theta_limit=torch.tensor(fov / 2.0, dtype=dtype),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class HeadsetRig:
    """Head-mounted stereo fisheye rig (see the module docstring for every axis).

    Attributes:
        T_head_device: ``(4, 4)`` M in the head frame.
        T_device_left, T_device_right: ``(4, 4)`` the cameras in M.
        camera_left, camera_right: egogeom camera models (unbatched).
        max_angle: the lens's physical half field of view (radians): rays further than this from
            the optical axis see nothing (black), even where the model could still project.
    """

    T_head_device: Tensor
    T_device_left: Tensor
    T_device_right: Tensor
    camera_left: CameraModel
    camera_right: CameraModel
    max_angle: float = math.radians(95.0)

    def __post_init__(self) -> None:
        for name in ("T_head_device", "T_device_left", "T_device_right"):
            t = as_tensor(f"HeadsetRig.{name}", getattr(self, name))
            check_trailing(f"HeadsetRig.{name}", t, (4, 4))
            if t.ndim != 2:
                raise ValueError(f"HeadsetRig.{name}: expected shape (4, 4), got {tuple(t.shape)}")
            object.__setattr__(self, name, t)
        if not 0.0 < self.max_angle <= math.pi:
            raise ValueError(
                f"HeadsetRig.max_angle: expected a value in (0, pi], got {self.max_angle!r}"
            )

    @property
    def T_head_left(self) -> Tensor:
        """``(4, 4)`` the left camera in the head frame."""
        return self.T_head_device @ self.T_device_left

    @property
    def T_head_right(self) -> Tensor:
        """``(4, 4)`` the right camera in the head frame."""
        return self.T_head_device @ self.T_device_right

    def poses(self, T_world_head: Tensor) -> dict[str, Tensor]:
        """World poses of the device and both cameras for head poses ``(..., 4, 4)``.

        Returns ``{"middle": T_world_device, "left": T_world_left, "right": T_world_right}``, each
        ``(..., 4, 4)``, with ``T_world_left = T_world_device @ T_device_left``.
        """
        check_floating("T_world_head", T_world_head)
        check_trailing("T_world_head", T_world_head, (4, 4))
        dev = T_world_head @ self.T_head_device.to(T_world_head)
        return {
            "middle": dev,
            "left": dev @ self.T_device_left.to(dev),
            "right": dev @ self.T_device_right.to(dev),
        }

    def ego_rig(self) -> Any:
        """The rig as :class:`egogeom.frames.EgoRig` (device frame = M, both cameras, y up)."""
        from egogeom.frames import EgoRig

        return EgoRig(
            self.T_device_left, self.T_device_right, (self.camera_left, self.camera_right)
        )

    def resized(self, width: int, height: int | None = None) -> HeadsetRig:
        """The same rig with both cameras resized to ``width`` x ``height`` images."""
        height = width if height is None else height
        return dataclasses.replace(
            self,
            camera_left=self.camera_left.resized(width, height),
            camera_right=self.camera_right.resized(width, height),
        )

    def jittered(
        self,
        generator: torch.Generator,
        translation_std: float = 0.004,
        rotation_std: float = math.radians(1.5),
        intrinsics_std: float = 0.005,
    ) -> HeadsetRig:
        """A per-actor copy: the mount on the head moves a few mm and degrees, each camera's
        intrinsics change by a fraction ``intrinsics_std`` (focal) and of the width (centre).

        The camera extrinsics stay those of the device (a rigid product), so only how the headset
        sits on the head and the per-unit calibration vary.
        """
        dtype = self.T_head_device.dtype
        noise = torch.randn(6, generator=generator, dtype=torch.float64).to(dtype)
        delta = se3.from_Rt(se3.exp_so3(noise[:3] * rotation_std), noise[3:] * translation_std)
        cams = []
        for cam in (self.camera_left, self.camera_right):
            n = (
                torch.randn(4, generator=generator, dtype=torch.float64).to(cam.dtype)
                * intrinsics_std
            )
            p = cam.params()
            cams.append(
                cam.replace(
                    fx=p["fx"] * (1 + n[0]),
                    fy=p["fy"] * (1 + n[0] + 0.2 * n[1]),
                    cx=p["cx"] + n[2] * cam.width,
                    cy=p["cy"] + n[3] * cam.height,
                )
            )
        return dataclasses.replace(
            self,
            T_head_device=self.T_head_device @ delta,
            camera_left=cams[0],
            camera_right=cams[1],
        )


def default_rig(
    resolution: int | tuple[int, int] = 256,
    fov: float = math.radians(190.0),
    baseline: float = 0.08,
    pitch: float = math.radians(40.0),
    toe_out: float = math.radians(10.0),
    forward: float = 0.15,
    down: float = 0.04,
    dtype: torch.dtype = torch.float64,
) -> HeadsetRig:
    """The surrogate Quest-like rig of the frame study (L 4 cm left of M, 40° down, 10° out).

    Args:
        resolution: square size, or (width, height).
        fov: full field of view of each fisheye (the image circle is inscribed in the image).
        baseline: distance between the camera centres (m); pitch: downward tilt of the cameras;
        toe_out: outward yaw of each camera; forward, down: M relative to the head centre (m).
    """
    w, h = (resolution, resolution) if isinstance(resolution, int) else resolution
    left, right = device_extrinsics(baseline, toe_out, pitch, dtype)
    cam = fisheye_camera(w, h, fov, dtype=dtype)
    return HeadsetRig(
        T_head_device=head_to_device(forward, down, pitch, dtype),
        T_device_left=left,
        T_device_right=right,
        camera_left=cam,
        camera_right=cam,
        max_angle=fov / 2.0,
    )
