r"""The FOV camera (Devernay-Faugeras; COLMAP's ``FOV``, Google Tango's fisheyes).

An ideal fisheye of field of view :math:`\omega` maps the pinhole radius :math:`r_u = \tan\theta`
to :math:`r_d = \arctan(2 r_u \tan(\omega/2)) / \omega`. Written with ``atan2`` it holds for every
angle, past 90 degrees too (``r_d`` grows monotonically to :math:`\pi / \omega` at 180)::

    r = |(x, y)|,  t = tan(omega / 2)
    r_d = atan2(2 t r, z) / omega,   m = r_d / r * (x, y)
    u = fx mx + cx,  v = fy my + cy

Back-projection is closed form: with :math:`\phi = \omega |m|` the ray is
:math:`(\sin\phi\, \hat m / (2t), \cos\phi)`, normalised. ``theta_max`` is ``theta_limit``
(default pi); a pixel is valid when :math:`\phi` is at most the angle ``theta_max`` maps to.
COLMAP computes :math:`r_u = |(x/z, y/z)|` and stops at 90 degrees; the atan2 form agrees with it
there. As :math:`\omega \to 0` the model tends to the pinhole; ``omega`` must lie in (0, pi).
"""

from __future__ import annotations

import dataclasses
import math

import torch
from torch import Tensor

from egogeom.cameras.base import CameraModel, FocalIntrinsics, register_model

__all__ = ["FOV", "fov_project", "fov_unproject"]


def fov_project(
    points: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor, omega: Tensor,
    theta_max: Tensor,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Projection. points ``(..., N, 3)``; the parameters ``(*batch,)``. Returns uv (zeros where
    invalid), valid."""
    info = torch.finfo(points.dtype)
    x, y, z = points.unbind(-1)
    nonzero = torch.maximum(x * x + y * y, z) > info.tiny
    # the origin becomes the axis point (invalid below): no 0/0 in the gradients
    x, y = torch.where(nonzero, x, 0.0), torch.where(nonzero, y, 0.0)
    z = torch.where(nonzero, z, 1.0)
    w, t = omega[..., None], torch.tan(omega[..., None] / 2)
    r2 = x * x + y * y + info.tiny
    r = torch.sqrt(r2 + info.eps * info.eps * z * z)  # r_d / r smooth through the axis
    scale = torch.atan2(2 * t * r, z) / (w * r)
    theta = torch.atan2(torch.sqrt(r2), z)
    valid = (theta <= theta_max[..., None]) & nonzero
    uv = torch.stack(
        [fx[..., None] * x * scale + cx[..., None], fy[..., None] * y * scale + cy[..., None]], -1
    )
    return torch.where(valid[..., None], uv, 0.0), valid


def fov_unproject(
    uv: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor, omega: Tensor,
    theta_max: Tensor,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Back-projection to unit rays (``(0, 0, 1)`` where invalid); arguments as
    :func:`fov_project`."""
    info = torch.finfo(uv.dtype)
    u, v = uv.unbind(-1)
    mx = (u - cx[..., None]) / fx[..., None]
    my = (v - cy[..., None]) / fy[..., None]
    w, t = omega[..., None], torch.tan(omega[..., None] / 2)
    tm = theta_max[..., None]
    # sin(pi) rounds below 0 in float32; atan2 would then give -pi
    phi_max = torch.atan2(2 * t * torch.sin(tm).clamp_min(0.0), torch.cos(tm))
    rd2 = mx * mx + my * my
    rd = torch.sqrt(rd2 + info.tiny)
    phi = w * rd
    valid = torch.isfinite(phi) & (phi <= phi_max * (1 + 16 * info.eps))
    phi = torch.where(valid, phi, 0.0)
    # sin(phi) / rd is smooth at the centre: its series there is omega (1 - phi^2 / 6)
    near = phi < 1e-4
    s_over = torch.where(near, w * (1 - phi * phi / 6), torch.sin(phi) / rd)
    ray = torch.stack([mx * s_over / (2 * t), my * s_over / (2 * t), torch.cos(phi)], -1)
    ray = ray / ray.norm(dim=-1, keepdim=True)
    axis = torch.zeros_like(ray)
    axis[..., 2] = 1.0
    return torch.where(valid[..., None], ray, axis), valid


@register_model
@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class FOV(FocalIntrinsics, CameraModel):
    """FOV camera (module docstring): ``omega`` in (0, pi), the ideal lens's field of view;
    ``theta_limit`` (default pi) caps the valid angle."""

    fx: Tensor
    fy: Tensor
    cx: Tensor
    cy: Tensor
    omega: Tensor
    width: int
    height: int
    theta_limit: Tensor = math.pi  # type: ignore[assignment]

    model = "fov"

    def _validate_params(self) -> None:
        self._check_intrinsics()
        if not bool(((self.omega > 0) & (self.omega < math.pi)).all()):
            raise ValueError("FOV.omega: expected values in (0, pi)")

    @property
    def theta_max(self) -> Tensor:
        return self.theta_limit * torch.ones_like(self.fx)

    def _project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        return fov_project(points, self.fx, self.fy, self.cx, self.cy, self.omega, self.theta_max)

    def _unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        return fov_unproject(uv, self.fx, self.fy, self.cx, self.cy, self.omega, self.theta_max)
