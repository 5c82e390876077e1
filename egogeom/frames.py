"""The rig frames of a head-mounted stereo camera: L, R (cameras), M (middle) and F (floor).

Definitions (``docs/frames.md`` has the figure and a worked example):

* ``T_world_left = T_world_device @ T_device_left`` (same for the right camera).
* **M**: origin = mean of the two camera origins; rotation = geodesic midpoint
  ``R_L exp(0.5 log(R_L^T R_R))`` (for two rotations the chordal mean, the slerp midpoint and the
  hemisphere-aligned quaternion sum are the same rotation). In the FRAME dataset M is the device
  frame (its ``egocam_left_to_egocam_middle`` transforms are ``T_middle_left``).
* **F** (the FRAME reference code with ``align_z_to="x"``): origin = M's origin dropped onto the
  floor plane along ``up``; ``y_F = up``; ``z_F`` = horizontal heading of M's x axis;
  ``x_F = y_F x z_F``. F keeps y = up whatever the world's up is, so heights in F are always the
  y coordinate. An optional ``offset`` is added to the y coordinate of everything expressed in F
  (the reference code's ``y_offset``, -0.75 m there, which puts F's origin 0.75 m above the floor).
* **History alignment**: predictions made in camera s's frame at step s are expressed in the latest
  F: ``T_F(t)_cam(s) = inv(T_world_F(t)) @ T_world_cam(s)``.

Degenerate heading. When M's x axis is (near) vertical its horizontal projection vanishes and the
heading is undefined; no continuous heading agrees with "heading of x" on the whole rotation group
(around the vertical the heading of x winds once). :func:`floor_frame` is exact outside a cone of
half-angle ``cone_deg`` (10 deg) around the vertical and blends, inside it, with the fallback
heading ``up x y_M`` (the horizontal direction perpendicular to M's y axis; when x_M is exactly
vertical it is the horizontal projection of ``+z_M`` if x_M points up, ``-z_M`` if down). The
fallback equals the x heading for pure pitching from a level pose, so looking straight down or up
gives the natural forward heading. The blend is C1 across the cone boundary and smooth inside; it
can only vanish where the two headings are opposite, which requires M's z axis above the horizon
(a body-facing rig looking up: the head pitched past vertical or upside down). There the output
is a finite fallback with finite gradients.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from egogeom import se3
from egogeom._checks import as_tensor, check_finite, check_floating, check_trailing

__all__ = [
    "UpLike",
    "resolve_up",
    "middle_frame",
    "floor_frame",
    "camera_poses",
    "floor_camera_transforms",
    "AlignedHistory",
    "align_to_latest_floor",
    "EgoRig",
]

UpLike = str | Sequence[float] | Tensor

_AXES = {"x": 0, "y": 1, "z": 2}
DEFAULT_CONE_DEG = 10.0


def resolve_up(
    up: UpLike, dtype: torch.dtype | None = None, device: torch.device | str | None = None
) -> Tensor:
    """The unit up vector ``(3,)`` from ``"y"``, ``"z"``, ``"-y"``, ... or a 3-vector."""
    if isinstance(up, str):
        key = up.strip().lower()
        sign = -1.0 if key.startswith("-") else 1.0
        key = key.lstrip("+-")
        if key not in _AXES:
            raise ValueError(
                f"up: expected 'x', 'y', 'z' (optionally signed) or a 3-vector, got {up!r}"
            )
        out = torch.zeros(3, dtype=dtype or torch.get_default_dtype(), device=device)
        out[_AXES[key]] = sign
        return out
    vec = as_tensor("up", up, dtype=dtype, device=device)
    check_trailing("up", vec, (3,))
    check_finite("up", vec)
    n = vec.norm(dim=-1, keepdim=True)
    if not bool((n > 1e-6).all()):
        raise ValueError("up: expected a non-zero 3-vector")
    return vec / n


def _cross(a: Tensor, b: Tensor) -> Tensor:
    a, b = torch.broadcast_tensors(a, b)
    return torch.linalg.cross(a, b, dim=-1)


def _check_pose(name: str, T: Tensor, check: bool) -> Tensor:
    if check:
        return se3.check_rigid(name, T)
    check_trailing(name, T, (4, 4))
    return T


# --------------------------------------------------------------------------- M
def middle_frame(T_world_left: Tensor, T_world_right: Tensor, *, check: bool = True) -> Tensor:
    """The middle frame M of two camera poses.

    Args:
        T_world_left: ``(..., 4, 4)`` left camera pose.
        T_world_right: ``(..., 4, 4)`` right camera pose; leading dims broadcast.
        check: validate shapes, finiteness and rigidity (a host sync; pass False in hot loops).

    Returns:
        ``(..., 4, 4)`` ``T_world_middle``: translation ``(t_L + t_R) / 2``, rotation
        ``R_L exp(0.5 log(R_L^T R_R))``. Differentiable (no SVD of ``R_L + R_R``, whose repeated
        singular values break its gradient); equivariant:
        ``middle(A @ L, A @ R) = A @ middle(L, R)``.
    """
    T_world_left = _check_pose("T_world_left", T_world_left, check)
    T_world_right = _check_pose("T_world_right", T_world_right, check).to(T_world_left.dtype)
    RL, RR = T_world_left[..., :3, :3], T_world_right[..., :3, :3]
    rel = se3.log_so3(RL.transpose(-1, -2) @ RR)
    R = RL @ se3.exp_so3(0.5 * rel)
    t = 0.5 * (T_world_left[..., :3, 3] + T_world_right[..., :3, 3])
    return se3.from_Rt(R, t)


# --------------------------------------------------------------------------- F
def _floor_heading(R: Tensor, up: Tensor, cone_deg: float) -> Tensor:
    """``(..., 3)`` unit horizontal z axis of F for M's rotation ``R: (..., 3, 3)`` (kernel)."""
    s0 = math.sin(math.radians(cone_deg))
    x, y = R[..., :, 0], R[..., :, 1]
    h = x - (x * up).sum(-1, keepdim=True) * up  # horizontal part of x_M
    r2 = (h * h).sum(-1, keepdim=True)
    outside = r2 >= s0 * s0
    # Exact branch: h / |h| (|h| >= s0 there; a safe denominator elsewhere keeps gradients finite).
    r = torch.sqrt(torch.where(outside, r2, torch.ones_like(r2)))
    exact = h / r
    # Fallback heading up x y_M; inside the cone |up x y_M| >= cos(cone) > 0.
    a = _cross(up, y)
    an2 = (a * a).sum(-1, keepdim=True)
    a_ok = an2 > 1e-12
    a_hat = a / torch.sqrt(torch.where(a_ok, an2, torch.ones_like(an2)))
    # Weights in q = |h|^2 / s0^2 only (smooth inside): w(s) = 1.5 s - 0.5 s^3 on the x heading and
    # m(s) = (1 - s^2)^2 on the fallback; w(1) = 1, w'(1) = m(1) = m'(1) = 0, so the blend meets
    # the exact branch with matching first derivatives. w * h / |h| = (1.5 - 0.5 q) / s0 * h.
    q = r2 / (s0 * s0)
    blend = ((1.5 - 0.5 * q) / s0) * h + (1.0 - q).square() * a_hat
    bn2 = (blend * blend).sum(-1, keepdim=True)
    b_ok = bn2 > 1e-12
    blend = torch.where(
        b_ok, blend / torch.sqrt(torch.where(b_ok, bn2, torch.ones_like(bn2))), a_hat
    )
    return torch.where(outside, exact, blend)


def floor_frame(
    T_world_middle: Tensor,
    up: UpLike = "y",
    floor_height: float | Tensor = 0.0,
    offset: float | Tensor = 0.0,
    *,
    cone_deg: float = DEFAULT_CONE_DEG,
    check: bool = True,
) -> Tensor:
    """The floor-aligned frame F of a middle frame M (FRAME, ``align_z_to="x"``).

    Axes of F in world coordinates (columns of its rotation):

    * ``y_F = up`` (for a z-up world ``y_F`` is the world's z: F's y is always the height axis);
    * ``z_F`` = normalized horizontal projection of M's x axis (its heading);
    * ``x_F = y_F x z_F`` (right-handed).

    Origin: M's origin dropped along ``up`` onto the floor plane ``p . up = floor_height``, then
    shifted by ``-offset * up``, so that ``offset`` is *added* to the y coordinate of every point
    expressed in F, as the FRAME reference code's ``y_offset`` (-0.75 there: origin 0.75 m above
    the floor; default 0: origin on the floor).

    Degenerate heading: exact wherever M's x axis is more than ``cone_deg`` from vertical; inside
    that cone the heading is blended smoothly (C1 at the cone boundary) with ``up x y_M``, which
    agrees with the x heading when the cone is entered by pitching from a level pose. The blend is
    continuous wherever M's z axis is at or below the horizon; it can only jump (to the finite
    fallback ``up x y_M``, with finite gradients) for poses with z_M above the horizon inside the
    cone. See the module docstring and ``docs/frames.md``.

    Args:
        T_world_middle: ``(..., 4, 4)`` pose of M.
        up: ``"y"`` (default), ``"z"``, ``"-y"``, ... or a ``(3,)`` vector.
        floor_height: floor plane offset along ``up`` (``(...)`` tensor or number).
        offset: the reference code's ``y_offset`` (``(...)`` tensor or number).
        cone_deg: half-angle of the blending cone around the vertical.
        check: validate the pose (a host sync; pass False in hot loops).

    Returns:
        ``(..., 4, 4)`` ``T_world_floor``.
    """
    T_world_middle = _check_pose("T_world_middle", T_world_middle, check)
    if not 0.0 < cone_deg < 90.0:
        raise ValueError(f"cone_deg: expected a value in (0, 90), got {cone_deg!r}")
    dt, dev = T_world_middle.dtype, T_world_middle.device
    u = resolve_up(up, dt, dev)
    fh = as_tensor("floor_height", floor_height, dtype=dt, device=dev)[..., None]
    off = as_tensor("offset", offset, dtype=dt, device=dev)[..., None]
    R = T_world_middle[..., :3, :3]
    t = T_world_middle[..., :3, 3]
    z = _floor_heading(R, u, cone_deg)
    yv = u.expand_as(z)
    xv = _cross(yv, z)
    origin = t - ((t * u).sum(-1, keepdim=True) - fh) * u - off * u
    return se3.from_Rt(torch.stack([xv, yv, z], -1), origin)


# --------------------------------------------------------------------------- rig transforms
def camera_poses(T_world_device: Tensor, T_device_cams: Tensor) -> Tensor:
    """``(..., V, 4, 4)`` poses ``T_world_device @ T_device_cam``."""
    check_trailing("T_world_device", T_world_device, (4, 4))
    check_trailing("T_device_cams", T_device_cams, (None, 4, 4))
    return T_world_device[..., None, :, :] @ T_device_cams.to(T_world_device.dtype)


def floor_camera_transforms(T_world_floor: Tensor, T_world_cams: Tensor) -> Tensor:
    """``(..., V, 4, 4)`` ``inv(T_world_floor) @ T_world_cam``; ``T_world_cams: (..., V, 4, 4)``."""
    check_trailing("T_world_floor", T_world_floor, (4, 4))
    check_trailing("T_world_cams", T_world_cams, (None, 4, 4))
    return se3.inverse(T_world_floor)[..., None, :, :] @ T_world_cams.to(T_world_floor.dtype)


class AlignedHistory(NamedTuple):
    """Output of :func:`align_to_latest_floor`."""

    #: ``(..., T, V, J, 3)`` every prediction expressed in the latest F.
    points: Tensor
    #: ``(..., T, V, 4, 4)`` ``T_F(t)_cam(s)`` for every step s and view.
    T_floor_cam: Tensor
    #: ``(..., 4, 4)`` the latest ``T_world_F(t)``.
    T_world_floor: Tensor


def align_to_latest_floor(
    points_cam: Tensor,
    T_world_device: Tensor,
    T_device_cams: Tensor,
    *,
    T_device_middle: Tensor | None = None,
    up: UpLike = "y",
    floor_height: float | Tensor = 0.0,
    offset: float | Tensor = 0.0,
    cone_deg: float = DEFAULT_CONE_DEG,
    check: bool = True,
) -> AlignedHistory:
    """Expresses a history of per-view predictions in the floor frame F of the latest step.

    ``T_F(t)_cam(s) = inv(T_world_F(t)) @ T_world_device(s) @ T_device_cam`` for every step s <= t
    (t = the last step), and the points are mapped with it (the STF input of FRAME).

    Args:
        points_cam: ``(..., T, V, J, 3)`` predictions of step s and view v in that camera's frame.
        T_world_device: ``(..., T, 4, 4)`` (tracked) device poses of the T steps, oldest first.
        T_device_cams: ``(V, 4, 4)`` or ``(..., V, 4, 4)`` extrinsics ``T_device_cam``.
        T_device_middle: ``(4, 4)`` or ``(..., 4, 4)`` pose of M in the device frame; None: M is
            the middle frame of views 0 and 1 (requires V = 2). Pass the identity when the device
            frame is M (as in the FRAME dataset).
        up, floor_height, offset, cone_deg: as in :func:`floor_frame`.
        check: validate inputs (host syncs; pass False in hot loops).

    Returns:
        :class:`AlignedHistory` ``(points, T_floor_cam, T_world_floor)``.
    """
    check_floating("points_cam", points_cam)
    check_trailing("points_cam", points_cam, (None, None, None, 3))
    T_world_device = _check_pose("T_world_device", T_world_device, check)
    T_device_cams = _check_pose("T_device_cams", T_device_cams, check)
    n_steps, n_views = points_cam.shape[-4], points_cam.shape[-3]
    if T_world_device.ndim < 3 or T_world_device.shape[-3] != n_steps:
        raise ValueError(
            f"T_world_device: expected shape (..., T={n_steps}, 4, 4) matching points_cam "
            f"{tuple(points_cam.shape)}, got {tuple(T_world_device.shape)}"
        )
    if T_device_cams.ndim < 3 or T_device_cams.shape[-3] != n_views:
        raise ValueError(
            f"T_device_cams: expected shape (..., V={n_views}, 4, 4) matching points_cam "
            f"{tuple(points_cam.shape)}, got {tuple(T_device_cams.shape)}"
        )
    if check:
        check_finite("points_cam", points_cam)
    dt = T_world_device.dtype
    # (..., T, V, 4, 4): broadcast the extrinsics over the time axis.
    T_world_cams = T_world_device[..., :, None, :, :] @ T_device_cams.to(dt)[..., None, :, :, :]
    if T_device_middle is None:
        if n_views != 2:
            raise ValueError(f"T_device_middle: required when V != 2 (got V = {n_views})")
        T_world_middle = middle_frame(
            T_world_cams[..., -1, 0, :, :], T_world_cams[..., -1, 1, :, :], check=False
        )
    else:
        T_device_middle = _check_pose(
            "T_device_middle", as_tensor("T_device_middle", T_device_middle, dtype=dt), check
        )
        T_world_middle = T_world_device[..., -1, :, :] @ T_device_middle
    T_world_floor = floor_frame(
        T_world_middle, up, floor_height, offset, cone_deg=cone_deg, check=False
    )
    T_floor_cam = se3.inverse(T_world_floor)[..., None, None, :, :] @ T_world_cams
    points = se3.transform_points(T_floor_cam, points_cam.to(dt))
    return AlignedHistory(points, T_floor_cam, T_world_floor)


# --------------------------------------------------------------------------- rig object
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
    """

    T_device_left: Tensor
    T_device_right: Tensor
    cameras: tuple[Any, Any] | None = None
    up: UpLike = "y"
    floor_height: float = 0.0
    offset: float = 0.0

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

    # -- transforms
    @property
    def T_device_cams(self) -> Tensor:
        """``(..., 2, 4, 4)`` left and right extrinsics stacked."""
        return torch.stack(torch.broadcast_tensors(self.T_device_left, self.T_device_right), -3)

    @property
    def T_device_middle(self) -> Tensor:
        """``(..., 4, 4)`` M in the device frame: ``T_world_middle = T_world_device @ this``."""
        return middle_frame(self.T_device_left, self.T_device_right, check=False)

    def _pose(self, T_world_device: Tensor) -> Tensor:
        return se3.check_rigid("T_world_device", T_world_device).to(self.T_device_left.dtype)

    def camera_poses(self, T_world_device: Tensor) -> tuple[Tensor, Tensor]:
        """``(T_world_left, T_world_right)``, each ``(..., 4, 4)``, for a ``(..., 4, 4)`` pose."""
        T = self._pose(T_world_device)
        return T @ self.T_device_left, T @ self.T_device_right

    def T_world_middle(self, T_world_device: Tensor) -> Tensor:
        """``(..., 4, 4)`` pose of M."""
        left, right = self.camera_poses(T_world_device)
        return middle_frame(left, right, check=False)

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
        T_world_floor = floor_frame(
            middle_frame(left, right, check=False),
            self.up,
            self.floor_height,
            self.offset,
            check=False,
        )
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
        )

    @classmethod
    def from_frame_dataset(
        cls,
        sequence_dir: str | os.PathLike[str],
        image_size: tuple[int, int] | None = None,
        normalized_intrinsics: bool | None = None,
        dtype: torch.dtype | None = None,
        **kwargs: Any,
    ) -> EgoRig:
        """Reads a FRAME-layout sequence's ``meta/``: the device frame is M.

        ``meta/transforms/egocam_{left,right}_to_egocam_middle.npz`` (``rotations (3, 3)``,
        ``translations (3,)``) give ``T_device_left``/``T_device_right``. With ``image_size =
        (width, height)`` the Kannala-Brandt cameras of ``meta/intrinsics/egocam_*.json``
        (``{"K", "d"}``) are loaded too; ``normalized_intrinsics`` says whether K is in FRAME's
        normalized form (first row / W, second row / H); None detects it (``cx <= 1``). Extra
        keyword arguments go to the constructor (``up``, ...).
        """
        dtype = dtype or torch.get_default_dtype()
        meta = os.path.join(os.fspath(sequence_dir), "meta")
        poses = []
        for side in ("left", "right"):
            path = os.path.join(meta, "transforms", f"egocam_{side}_to_egocam_middle.npz")
            if not os.path.isfile(path):
                raise FileNotFoundError(f"EgoRig.from_frame_dataset: missing {path}")
            try:
                with np.load(path, allow_pickle=False) as f:
                    R = torch.as_tensor(np.asarray(f["rotations"], dtype=np.float64)).reshape(3, 3)
                    t = torch.as_tensor(np.asarray(f["translations"], dtype=np.float64)).reshape(3)
            except (KeyError, ValueError, OSError, RuntimeError) as err:
                raise ValueError(f"EgoRig.from_frame_dataset: cannot read {path}: {err}") from err
            poses.append(se3.from_Rt(R, t).to(dtype))
        cams = None
        if image_size is not None:
            from egogeom.cameras.kannala_brandt import KannalaBrandt

            width, height = image_size
            loaded = []
            for side in ("left", "right"):
                path = os.path.join(meta, "intrinsics", f"egocam_{side}.json")
                try:
                    with open(path) as fh:
                        calib = json.load(fh)
                    K = torch.as_tensor(calib["K"], dtype=dtype)
                    d = torch.as_tensor(calib["d"], dtype=dtype).reshape(-1)
                except (OSError, KeyError, ValueError, TypeError) as err:
                    raise ValueError(
                        f"EgoRig.from_frame_dataset: cannot read {path}: {err}"
                    ) from err
                if K.shape != (3, 3) or d.shape != (4,):
                    raise ValueError(
                        f"EgoRig.from_frame_dataset: {path}: expected K (3, 3) and d (4,), "
                        f"got {tuple(K.shape)} and {tuple(d.shape)}"
                    )
                norm = (
                    bool(K[0, 2] <= 1.0) if normalized_intrinsics is None else normalized_intrinsics
                )
                if norm:
                    K = K * torch.tensor([[width], [height], [1.0]], dtype=dtype)
                loaded.append(KannalaBrandt.from_K_d(K, d, width, height))
            cams = (loaded[0], loaded[1])
        return cls(T_device_left=poses[0], T_device_right=poses[1], cameras=cams, **kwargs)
