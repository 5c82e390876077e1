r"""Unified camera model (UCM, Geyer/Mei) in the alpha parameterisation.

With :math:`d = \lVert p \rVert`:

.. math::
    u = f_x \frac{x}{\alpha d + (1 - \alpha) z} + c_x, \qquad
    v = f_y \frac{y}{\alpha d + (1 - \alpha) z} + c_y, \qquad \alpha \in [0, 1].

This is Mei's model with :math:`\xi = \alpha / (1 - \alpha)` and focal lengths scaled by
:math:`1 - \alpha`, but it stays finite at :math:`\alpha = 1`. :math:`\alpha = 0` is the
pinhole, :math:`\alpha = 1/2` the stereographic projection :math:`r = 2 f \tan(\theta / 2)`.

Validity. With :math:`w = \min(\alpha, 1 - \alpha) / \max(\alpha, 1 - \alpha)` a point projects
validly (the map is injective and the denominator positive) iff :math:`z > -w d`, i.e.
:math:`\theta < \theta_{max} = \arccos(-w)`. A pixel with
:math:`m = ((u - c_x)/f_x, (v - c_y)/f_y)`,
:math:`r^2 = \lVert m \rVert^2` back-projects iff :math:`1 - (2\alpha - 1) r^2 > 0` (always true
for :math:`\alpha \le 1/2`), to the ray

.. math::
    \Big(m_x,\; m_y,\;
    \frac{1 - \alpha^2 r^2}{\alpha \sqrt{1 - (2\alpha - 1) r^2} + 1 - \alpha}\Big).
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from egogeom._numeric import safe_norm, safe_sqrt
from egogeom.cameras.base import CameraModel, FocalIntrinsics, register_model

__all__ = ["UCM"]


def _unit(v: Tensor, ok: Tensor) -> Tensor:
    """Normalises ``v`` (..., 3) where ``ok``; the placeholder ray (0, 0, 1) elsewhere."""
    n = safe_norm(v)
    good = ok & (n > 0)
    out = v / torch.where(good, n, torch.ones_like(n))[..., None]
    axis = torch.zeros_like(v)
    axis[..., 2] = 1.0
    return torch.where(good[..., None], out, axis)


def _unified_mz(alpha: Tensor, r2: Tensor) -> tuple[Tensor, Tensor]:
    """The z of the unnormalised ray of the unified family at squared normalized radius ``r2``.

    ``mz = (1 - alpha^2 r2) / (alpha sqrt(1 - (2 alpha - 1) r2) + 1 - alpha)``, valid while the
    root's argument is positive (UCM; EUCM with ``r2 = beta r^2``; Double Sphere's inner sphere).
    """
    arg = 1 - (2 * alpha - 1) * r2
    valid = arg > 0
    den = alpha * safe_sqrt(arg, valid) + 1 - alpha  # >= 1 - alpha > 0, or = s > 0 at alpha = 1
    return (1 - alpha * alpha * r2) / torch.where(valid, den, torch.ones_like(den)), valid


def _ucm_w(alpha: Tensor) -> Tensor:
    """w = alpha/(1-alpha) for alpha <= 1/2, (1-alpha)/alpha above; the denominator is >= 1/2."""
    return torch.minimum(alpha, 1 - alpha) / torch.maximum(alpha, 1 - alpha)


def _angle_of_cos(c: Tensor) -> Tensor:
    """arccos(c) as atan2(sqrt(1 - c^2), c): finite gradients at c = +-1 (acos' is infinite)."""
    s2 = 1 - c * c
    return torch.atan2(safe_sqrt(s2, s2 > 0), c)


def _check_focal_alpha(name: str, fx: Tensor, fy: Tensor, alpha: Tensor) -> None:
    if not bool((fx > 0).all() and (fy > 0).all()):
        raise ValueError(f"{name}: focal lengths fx, fy must be positive")
    if not bool(((alpha >= 0) & (alpha <= 1)).all()):
        raise ValueError(
            f"{name}.alpha: expected values in [0, 1], got {alpha.detach().cpu().tolist()}"
        )


@register_model
@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class UCM(FocalIntrinsics, CameraModel):
    """Unified camera model (alpha form); ``alpha`` in [0, 1]. See the module docstring."""

    fx: Tensor
    fy: Tensor
    cx: Tensor
    cy: Tensor
    alpha: Tensor
    width: int
    height: int

    model = "ucm"

    def _validate_params(self) -> None:
        _check_focal_alpha("UCM", self.fx, self.fy, self.alpha)

    @property
    def theta_max(self) -> Tensor:
        w = _ucm_w(self.alpha)
        return _angle_of_cos(-w)

    def _project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        x, y, z = points.unbind(-1)
        fx, fy, cx, cy, alpha = (
            p[..., None] for p in (self.fx, self.fy, self.cx, self.cy, self.alpha)
        )
        d = safe_norm(points)
        valid = z > -_ucm_w(alpha) * d  # false at the origin (0 > 0)
        den = alpha * d + (1 - alpha) * z  # > 0 wherever valid
        den = torch.where(valid, den, torch.ones_like(den))
        uv = torch.stack([fx * x / den + cx, fy * y / den + cy], -1)
        return torch.where(valid[..., None], uv, torch.zeros_like(uv)), valid

    def _unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        fx, fy, cx, cy, alpha = (
            p[..., None] for p in (self.fx, self.fy, self.cx, self.cy, self.alpha)
        )
        mx = (uv[..., 0] - cx) / fx
        my = (uv[..., 1] - cy) / fy
        mz, valid = _unified_mz(alpha, mx * mx + my * my)
        rays = torch.stack([mx, my, mz], -1)
        valid = valid & torch.isfinite(rays).all(-1)
        return _unit(rays, valid), valid
