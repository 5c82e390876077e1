"""Thin-prism fisheye (COLMAP's and OpenMVG's ``THIN_PRISM_FISHEYE``; ETH3D's fisheye rigs).

Kannala-Brandt's radial polynomial, with tangential and thin-prism terms evaluated on the
*equidistant* normalized point (Fisheye624 evaluates them on the radially distorted one, so
neither model contains the other). In the atan2 form, exact past 90 degrees::

    theta = atan2(r, z),  r = |(x, y)|,  m = theta / r * (x, y),  rho2 = |m|^2 = theta^2
    mx' = mx R + 2 p1 mx my + p2 (rho2 + 2 mx^2) + sx1 rho2
    my' = my R + 2 p2 mx my + p1 (rho2 + 2 my^2) + sy1 rho2
    R = 1 + k1 rho2 + k2 rho2^2 + k3 rho2^3 + k4 rho2^4
    u = fx mx' + cx,  v = fy my' + cy

Parameters ``k = (k1, k2, k3, k4)``, ``p = (p1, p2)``, ``s = (sx1, sy1)``; pixel centres at
integers (COLMAP's principal point is 0.5 px larger, :mod:`egogeom.io.formats.colmap` converts).
COLMAP computes ``theta = atan(|(x/z, y/z)|)`` and so stops at 90 degrees; the atan2 form agrees
with it there and goes on.

``theta_max`` is the smaller of ``theta_limit`` and the first fold of the radial part
``theta R(theta^2)`` (as :class:`~egogeom.cameras.KannalaBrandt`). Inverse: 2D Newton on the whole
map ``m -> m'`` from ``m = m' / R(|m'|^2)``; a pixel is valid when the solve converged and
``|m| <= theta_max``. Gradients of the inverse follow the implicit function theorem: the solve
runs without autograd and one differentiable Newton step from the detached root, with the
detached Jacobian, gives the exact first derivatives.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from egogeom.cameras.base import CameraModel, FocalIntrinsics, register_model
from egogeom.cameras.kannala_brandt import kb_theta_max

__all__ = ["ThinPrismFisheye", "thin_prism_project", "thin_prism_unproject"]

_STEPS = {torch.float32: 10, torch.float64: 16}


def _distort(mx: Tensor, my: Tensor, k: Tensor, p: Tensor, s: Tensor) -> tuple[Tensor, Tensor]:
    """The equidistant point ``m`` -> ``m'`` (module docstring); parameters ``(*batch, n)``."""
    k1, k2, k3, k4 = (k[..., None, i] for i in range(4))
    p1, p2, sx, sy = p[..., None, 0], p[..., None, 1], s[..., None, 0], s[..., None, 1]
    rho2 = mx * mx + my * my
    radial = 1 + rho2 * (k1 + rho2 * (k2 + rho2 * (k3 + rho2 * k4)))
    xy = mx * my
    out_x = mx * radial + 2 * p1 * xy + p2 * (rho2 + 2 * mx * mx) + sx * rho2
    out_y = my * radial + 2 * p2 * xy + p1 * (rho2 + 2 * my * my) + sy * rho2
    return out_x, out_y


def _jacobian(mx: Tensor, my: Tensor, k: Tensor, p: Tensor, s: Tensor) -> tuple[Tensor, ...]:
    """``d m' / d m`` as (a, b, c, d) = [[a, b], [c, d]]."""
    k1, k2, k3, k4 = (k[..., None, i] for i in range(4))
    p1, p2, sx, sy = p[..., None, 0], p[..., None, 1], s[..., None, 0], s[..., None, 1]
    rho2 = mx * mx + my * my
    radial = 1 + rho2 * (k1 + rho2 * (k2 + rho2 * (k3 + rho2 * k4)))
    slope = 2 * (k1 + rho2 * (2 * k2 + rho2 * (3 * k3 + rho2 * 4 * k4)))  # d R / d m = slope m
    a = radial + slope * mx * mx + 2 * p1 * my + 6 * p2 * mx + 2 * sx * mx
    b = slope * mx * my + 2 * p1 * mx + 2 * p2 * my + 2 * sx * my
    c = slope * mx * my + 2 * p2 * my + 2 * p1 * mx + 2 * sy * mx
    d = radial + slope * my * my + 2 * p2 * mx + 6 * p1 * my + 2 * sy * my
    return a, b, c, d


def thin_prism_project(
    points: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor,
    k: Tensor, p: Tensor, s: Tensor, theta_max: Tensor,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Projection. points ``(..., N, 3)``; fx..cy, theta_max ``(*batch,)``; k ``(*batch, 4)``,
    p and s ``(*batch, 2)``. Returns uv (zeros where invalid), valid."""
    info = torch.finfo(points.dtype)
    x, y, z = points.unbind(-1)
    r2 = x * x + y * y + info.tiny
    r = torch.sqrt(r2 + info.eps * info.eps * z * z)  # theta / r smooth through the axis
    theta = torch.atan2(r, z)
    mx, my = x * (theta / r), y * (theta / r)
    dx, dy = _distort(mx, my, k, p, s)
    valid = (theta <= theta_max[..., None]) & (torch.maximum(r2, z) > info.tiny)
    uv = torch.stack([fx[..., None] * dx + cx[..., None], fy[..., None] * dy + cy[..., None]], -1)
    return torch.where(valid[..., None], uv, 0.0), valid


def thin_prism_unproject(
    uv: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor,
    k: Tensor, p: Tensor, s: Tensor, theta_max: Tensor,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Back-projection to unit rays (``(0, 0, 1)`` where invalid), implicit gradients;
    arguments as :func:`thin_prism_project`."""
    info = torch.finfo(uv.dtype)
    u, v = uv.unbind(-1)
    tx = (u - cx[..., None]) / fx[..., None]
    ty = (v - cy[..., None]) / fy[..., None]
    kd, pd, sd = k.detach(), p.detach(), s.detach()
    with torch.no_grad():
        gx, gy = tx.detach(), ty.detach()
        rho2 = gx * gx + gy * gy
        kk = [kd[..., None, i] for i in range(4)]
        radial = 1 + rho2 * (kk[0] + rho2 * (kk[1] + rho2 * (kk[2] + rho2 * kk[3])))
        radial = torch.where(radial > 0.1, radial, 1.0)
        mx, my = gx / radial, gy / radial
        for _ in range(_STEPS.get(uv.dtype, 16)):
            ex, ey = (w - g for w, g in zip(_distort(mx, my, kd, pd, sd), (gx, gy), strict=True))
            a, b, c, d = _jacobian(mx, my, kd, pd, sd)
            det = a * d - b * c
            det = torch.where(det.abs() > info.tiny, det, info.tiny)
            mx = mx - (d * ex - b * ey) / det
            my = my - (-c * ex + a * ey) / det
        ex, ey = (w - g for w, g in zip(_distort(mx, my, kd, pd, sd), (gx, gy), strict=True))
        converged = torch.hypot(ex, ey) <= 1e3 * info.eps * (1 + torch.hypot(gx, gy))
        a, b, c, d = _jacobian(mx, my, kd, pd, sd)
        det = a * d - b * c
        det = torch.where(det.abs() > info.tiny, det, info.tiny)
        finite = torch.isfinite(mx) & torch.isfinite(my)
        mx, my = torch.where(finite, mx, 0.0), torch.where(finite, my, 0.0)
    # one differentiable Newton step from the detached root (detached Jacobian)
    ex, ey = (w - t for w, t in zip(_distort(mx, my, k, p, s), (tx, ty), strict=True))
    mx = mx - (d * ex - b * ey) / det
    my = my - (-c * ex + a * ey) / det
    theta = torch.sqrt(mx * mx + my * my + info.tiny)
    valid = converged & finite & (theta <= theta_max[..., None] * (1 + 16 * info.eps))
    theta_c = torch.minimum(theta, theta_max[..., None])
    scale = torch.sin(theta_c) / theta  # m = theta * (x, y) / r: (x, y) = sin(theta) m / |m|
    ray = torch.stack([mx * scale, my * scale, torch.cos(theta_c)], -1)
    axis = torch.zeros_like(ray)
    axis[..., 2] = 1.0
    return torch.where(valid[..., None], ray, axis), valid


@register_model
@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class ThinPrismFisheye(FocalIntrinsics, CameraModel):
    """Thin-prism fisheye camera (module docstring): ``k (*batch, 4)``, ``p (*batch, 2)``,
    ``s (*batch, 2)``; ``theta_limit`` (default pi) caps the valid angle, the cap used is
    :attr:`theta_max`."""

    fx: Tensor
    fy: Tensor
    cx: Tensor
    cy: Tensor
    k: Tensor
    p: Tensor
    s: Tensor
    width: int
    height: int
    theta_limit: Tensor = math.pi  # type: ignore[assignment]

    model = "thin_prism_fisheye"
    vector_params = {"k": 4, "p": 2, "s": 2}
    derived = {"_theta_max": 0}
    if TYPE_CHECKING:
        _theta_max: Tensor = dataclasses.field(init=False)

    def _mirror_changes(self) -> dict[str, Tensor]:
        # m -> (-mx, my): p2 and sx1 change sign (module docstring's terms)
        sign_p = torch.tensor([1.0, -1.0], dtype=self.dtype, device=self.device)
        sign_s = torch.tensor([-1.0, 1.0], dtype=self.dtype, device=self.device)
        return {"cx": (self.width - 1) - self.cx, "p": self.p * sign_p, "s": self.s * sign_s}

    def _validate_params(self) -> None:
        self._check_intrinsics()
        object.__setattr__(self, "_theta_max", kb_theta_max(self.k, self.theta_limit))

    @property
    def theta_max(self) -> Tensor:
        return self._theta_max

    def _project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        return thin_prism_project(
            points, self.fx, self.fy, self.cx, self.cy, self.k, self.p, self.s, self.theta_max
        )

    def _unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        return thin_prism_unproject(
            uv, self.fx, self.fy, self.cx, self.cy, self.k, self.p, self.s, self.theta_max
        )
