"""Fisheye624 (Project Aria, Ego-Exo4D; COLMAP's ``RAD_TAN_THIN_PRISM_FISHEYE``).

Kannala-Brandt with six radial terms, then tangential and thin-prism terms on the distorted
normalized point (atan2 form, exact past 90 degrees like :class:`KannalaBrandt`)::

    theta = atan2(r, z),  r = |(x, y)|
    d(theta) = theta (1 + k0 theta^2 + k1 theta^4 + ... + k5 theta^12)
    m = d / r * (x, y),  rho2 = |m|^2,  t = 2 (p0 mx + p1 my)
    mx' = mx + t mx + p0 rho2 + s0 rho2 + s1 rho2^2
    my' = my + t my + p1 rho2 + s2 rho2 + s3 rho2^2
    u = fx mx' + cx,  v = fy my' + cy

Parameters ``k = (k0..k5)``, ``p = (p0, p1)``, ``s = (s0..s3)``, pixel centres at integers
(COLMAP's principal point is 0.5 px larger, :mod:`egogeom.io.formats.colmap` converts).

``theta_max`` is the smaller of ``theta_limit`` and the first angle in (0, pi] where ``d'`` = 0.
Inverse: Newton on the 2D map ``m -> m'`` (a fixed number of steps from ``m = m'``; its Jacobian
is ``I`` plus the small tangential and prism terms), then Newton with bisection safeguards on
``d(theta) = |m|`` in ``[0, theta_max]``; a pixel is valid when ``|m| <= d(theta_max)`` and the 2D
solve converged. Gradients of the inverse follow the implicit function theorem, as for
:class:`KannalaBrandt`: both solves run without autograd and one differentiable Newton step each,
from the detached roots with detached Jacobians, gives the exact first derivatives.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from egogeom.cameras.base import CameraModel, FocalIntrinsics, register_model
from egogeom.cameras.kannala_brandt import first_fold, unit_ray

__all__ = ["Fisheye624", "f624_project", "f624_unproject", "f624_theta_max"]

_STEPS_2D = {torch.float32: 6, torch.float64: 10}
_STEPS_1D = {torch.float32: 12, torch.float64: 20}


def _radial(t2: Tensor, k: Tensor) -> Tensor:
    """``1 + k0 t2 + ... + k5 t2^6`` for ``k: (*batch, 6)`` against ``t2: (..., N)``."""
    out = torch.zeros_like(t2) + k[..., None, 5]
    for i in range(4, -1, -1):
        out = out * t2 + k[..., None, i]
    return out * t2 + 1


def _radial_derivative(t2: Tensor, k: Tensor) -> Tensor:
    """``d'(theta) = 1 + 3 k0 t2 + 5 k1 t2^2 + ... + 13 k5 t2^6``."""
    out = torch.zeros_like(t2) + 13 * k[..., None, 5]
    for i in range(4, -1, -1):
        out = out * t2 + (2 * i + 3) * k[..., None, i]
    return out * t2 + 1


def f624_theta_max(k: Tensor, theta_limit: Tensor | float = math.pi) -> Tensor:
    """``(*batch,)`` min(theta_limit, first root of d' in (0, pi]); no gradient, no host sync."""
    return first_fold(lambda th, kk: _radial_derivative(th * th, kk), k, theta_limit)


def _tangential(mx: Tensor, my: Tensor, p: Tensor, s: Tensor) -> tuple[Tensor, Tensor]:
    """``m -> m'`` (the tangential and thin-prism terms added to the radial point)."""
    p0, p1 = p[..., None, 0], p[..., None, 1]
    rho2 = mx * mx + my * my
    t = 2 * (p0 * mx + p1 * my)
    prism_x = rho2 * (s[..., None, 0] + s[..., None, 1] * rho2)
    prism_y = rho2 * (s[..., None, 2] + s[..., None, 3] * rho2)
    return mx + t * mx + p0 * rho2 + prism_x, my + t * my + p1 * rho2 + prism_y


def _tangential_jacobian(mx: Tensor, my: Tensor, p: Tensor, s: Tensor) -> tuple[Tensor, ...]:
    """``d m' / d m`` as (a, b, c, d) = [[a, b], [c, d]]."""
    p0, p1 = p[..., None, 0], p[..., None, 1]
    s0, s1, s2, s3 = (s[..., None, i] for i in range(4))
    rho2 = mx * mx + my * my
    t = 2 * (p0 * mx + p1 * my)
    gx = s0 + 2 * s1 * rho2  # d(prism_x)/d(rho2)
    gy = s2 + 2 * s3 * rho2
    a = 1 + t + 2 * p0 * mx + 2 * p0 * mx + 2 * mx * gx
    b = 2 * p1 * mx + 2 * p0 * my + 2 * my * gx
    c = 2 * p0 * my + 2 * p1 * mx + 2 * mx * gy
    d = 1 + t + 2 * p1 * my + 2 * p1 * my + 2 * my * gy
    return a, b, c, d


def f624_project(
    points: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor,
    k: Tensor, p: Tensor, s: Tensor, theta_max: Tensor,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Fisheye624 projection. points ``(..., N, 3)``; fx..cy, theta_max ``(*batch,)``; k
    ``(*batch, 6)``, p ``(*batch, 2)``, s ``(*batch, 4)``. Returns uv (zeros where invalid),
    valid."""
    info = torch.finfo(points.dtype)
    x, y, z = points.unbind(-1)
    r2 = x * x + y * y + info.tiny
    r = torch.sqrt(r2 + info.eps * info.eps * z * z)  # theta / r smooth through the axis
    theta = torch.atan2(r, z)
    scale = theta / r * _radial(theta * theta, k)
    mx, my = x * scale, y * scale
    mxd, myd = _tangential(mx, my, p, s)
    valid = (theta <= theta_max[..., None]) & (torch.maximum(r2, z) > info.tiny)
    uv = torch.stack([fx[..., None] * mxd + cx[..., None], fy[..., None] * myd + cy[..., None]], -1)
    return torch.where(valid[..., None], uv, 0.0), valid


def f624_unproject(
    uv: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor,
    k: Tensor, p: Tensor, s: Tensor, theta_max: Tensor,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Fisheye624 back-projection to unit rays (``(0, 0, 1)`` where invalid), implicit
    gradients; arguments as :func:`f624_project`."""
    info = torch.finfo(uv.dtype)
    u, v = uv.unbind(-1)
    tx = (u - cx[..., None]) / fx[..., None]
    ty = (v - cy[..., None]) / fy[..., None]
    pd, sd, kd = p.detach(), s.detach(), k.detach()
    with torch.no_grad():
        mx, my = tx.detach().clone(), ty.detach().clone()
        for _ in range(_STEPS_2D.get(uv.dtype, 10)):
            fxv, fyv = _tangential(mx, my, pd, sd)
            a, b, c, d = _tangential_jacobian(mx, my, pd, sd)
            det = a * d - b * c
            ex, ey = fxv - tx.detach(), fyv - ty.detach()
            mx = mx - (d * ex - b * ey) / det
            my = my - (-c * ex + a * ey) / det
        fxv, fyv = _tangential(mx, my, pd, sd)
        converged = torch.hypot(fxv - tx.detach(), fyv - ty.detach()) <= 1e3 * info.eps * (
            1 + torch.hypot(tx.detach(), ty.detach())
        )
        a, b, c, d = _tangential_jacobian(mx, my, pd, sd)
        det = a * d - b * c
    # one differentiable 2D Newton step from the detached root (detached Jacobian)
    ex, ey = (w - t for w, t in zip(_tangential(mx, my, p, s), (tx, ty), strict=True))
    mx = mx - (d * ex - b * ey) / det
    my = my - (-c * ex + a * ey) / det
    td = torch.sqrt(mx * mx + my * my + info.tiny)
    tmax = theta_max[..., None]
    dmax = tmax * _radial(tmax * tmax, k)
    valid = converged & (td <= dmax * (1 + 16 * info.eps))
    td_c = torch.minimum(td, dmax)
    with torch.no_grad():
        tdn, lo = td_c.detach(), torch.zeros_like(td_c)
        hi = tmax.detach().expand_as(tdn).clone()
        th = torch.minimum(tdn, hi)
        for _ in range(_STEPS_1D.get(uv.dtype, 20)):
            t2 = th * th
            f = th * _radial(t2, kd) - tdn
            dp = _radial_derivative(t2, kd)
            above = f > 0
            hi, lo = torch.where(above, th, hi), torch.where(above, lo, th)
            new = th - f / dp
            th = torch.where((new >= lo) & (new <= hi), new, 0.5 * (lo + hi))
        dprime = _radial_derivative(th * th, kd)
        dprime = torch.where(dprime > 0, dprime, 1.0)
    theta = th - (th * _radial(th * th, k) - td_c) / dprime
    return unit_ray(mx, my, theta, _radial(theta * theta, k), valid), valid


@register_model
@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class Fisheye624(FocalIntrinsics, CameraModel):
    """Fisheye624 camera (module docstring): ``k (*batch, 6)``, ``p (*batch, 2)``, ``s (*batch,
    4)``; ``theta_limit`` (default pi) caps the valid angle, the cap used is :attr:`theta_max`."""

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

    model = "fisheye624"
    vector_params = {"k": 6, "p": 2, "s": 4}
    derived = {"_theta_max": 0}
    if TYPE_CHECKING:
        _theta_max: Tensor = dataclasses.field(init=False)

    def _mirror_changes(self) -> dict[str, Tensor]:
        # m -> (-mx, my): p0 and the x prism terms s0, s1 change sign (the radial part does not)
        sign_p = torch.tensor([-1.0, 1.0], dtype=self.dtype, device=self.device)
        sign_s = torch.tensor([-1.0, -1.0, 1.0, 1.0], dtype=self.dtype, device=self.device)
        return {"cx": (self.width - 1) - self.cx, "p": self.p * sign_p, "s": self.s * sign_s}

    def _validate_params(self) -> None:
        self._check_intrinsics()
        object.__setattr__(self, "_theta_max", f624_theta_max(self.k, self.theta_limit))

    @property
    def theta_max(self) -> Tensor:
        return self._theta_max

    def _project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        return f624_project(
            points, self.fx, self.fy, self.cx, self.cy, self.k, self.p, self.s, self.theta_max
        )

    def _unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        return f624_unproject(
            uv, self.fx, self.fy, self.cx, self.cy, self.k, self.p, self.s, self.theta_max
        )
