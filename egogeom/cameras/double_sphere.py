r"""Double Sphere camera model (Usenko, Demmel, Cremers 2018).

A point is projected onto a unit sphere, the sphere is shifted by :math:`\xi` along the optical
axis, and the result is projected by the UCM with parameter :math:`\alpha`:

.. math::
    d_1 = \lVert p \rVert,\quad z_s = \xi d_1 + z,\quad d_2 = \sqrt{x^2 + y^2 + z_s^2},\quad
    u = f_x \frac{x}{\alpha d_2 + (1 - \alpha) z_s} + c_x,\quad
    v = f_y \frac{y}{\alpha d_2 + (1 - \alpha) z_s} + c_y.

Parameters: :math:`\xi \in [-1, 1]`, :math:`\alpha \in [0, 1]`.

Validity. The UCM step is valid iff :math:`z_s > -w_1 d_2` with
:math:`w_1 = \min(\alpha, 1-\alpha)/\max(\alpha, 1-\alpha)`. On the unit sphere
(:math:`z = \cos\theta`) that is :math:`\cos\theta + \xi > -w_1\sqrt{1 + 2\xi\cos\theta + \xi^2}`,
whose boundary is :math:`\cos\theta = -w_2` with

.. math::
    w_2 = \frac{w_1 + \xi}{\sqrt{2 w_1 \xi + \xi^2 + 1}},

so project is valid iff :math:`z > -w_2 d_1` and :math:`\theta_{max} = \arccos(-w_2)`.

Back-projection of :math:`m = ((u - c_x)/f_x, (v - c_y)/f_y)`, :math:`r^2 = \lVert m\rVert^2`:
valid iff :math:`1 - (2\alpha - 1) r^2 > 0`;
:math:`m_z = (1 - \alpha^2 r^2) / (\alpha\sqrt{1 - (2\alpha - 1) r^2} + 1 - \alpha)` (the UCM
inverse onto the shifted sphere), then the line from the shifted centre meets the unit sphere at

.. math::
    \frac{m_z \xi + \sqrt{m_z^2 + (1 - \xi^2) r^2}}{m_z^2 + r^2} (m_x, m_y, m_z) - (0, 0, \xi).

A back-projected ray is also required to satisfy the project condition, so both masks agree.
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from egogeom._numeric import safe_norm, safe_sqrt
from egogeom.cameras.base import CameraModel, FocalIntrinsics, register_model
from egogeom.cameras.ucm import (
    _angle_of_cos,
    _check_focal_alpha,
    _ucm_w,
    _unified_mz,
    _unit,
)

__all__ = ["DoubleSphere"]


def _ds_w2(xi: Tensor, alpha: Tensor) -> Tensor:
    """cos(theta_max) = -w2, the exact boundary of the UCM condition on the shifted sphere."""
    w1 = _ucm_w(alpha)
    one_m = 1 - w1 * w1
    # 1 - xi^2 (1 - w1^2) >= 0 for |xi| <= 1; the clamp only guards rounding.
    root = torch.sqrt((1 - xi * xi * one_m).clamp_min(torch.finfo(xi.dtype).tiny))
    return xi * one_m + w1 * root


@register_model
@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class DoubleSphere(FocalIntrinsics, CameraModel):
    """Double Sphere model; ``xi`` in [-1, 1], ``alpha`` in [0, 1]. See the module docstring."""

    fx: Tensor
    fy: Tensor
    cx: Tensor
    cy: Tensor
    xi: Tensor
    alpha: Tensor
    width: int
    height: int

    model = "double_sphere"

    def _validate_params(self) -> None:
        _check_focal_alpha("DoubleSphere", self.fx, self.fy, self.alpha)
        if not bool(((self.xi >= -1) & (self.xi <= 1)).all()):
            raise ValueError(
                "DoubleSphere.xi: expected values in [-1, 1], "
                f"got {self.xi.detach().cpu().tolist()}"
            )

    @property
    def theta_max(self) -> Tensor:
        return _angle_of_cos((-_ds_w2(self.xi, self.alpha)).clamp(-1.0, 1.0))

    def _project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        x, y, z = points.unbind(-1)
        fx, fy, cx, cy, xi, alpha = (
            p[..., None] for p in (self.fx, self.fy, self.cx, self.cy, self.xi, self.alpha)
        )
        d1 = safe_norm(points)
        valid = z > -_ds_w2(xi, alpha) * d1  # false at the origin
        zs = xi * d1 + z
        d2sq = x * x + y * y + zs * zs
        d2 = safe_sqrt(d2sq, d2sq > 0)
        den = alpha * d2 + (1 - alpha) * zs
        valid = valid & (den > 0)
        den = torch.where(valid, den, torch.ones_like(den))
        uv = torch.stack([fx * x / den + cx, fy * y / den + cy], -1)
        return torch.where(valid[..., None], uv, torch.zeros_like(uv)), valid

    def _unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        fx, fy, cx, cy, xi, alpha = (
            p[..., None] for p in (self.fx, self.fy, self.cx, self.cy, self.xi, self.alpha)
        )
        mx = (uv[..., 0] - cx) / fx
        my = (uv[..., 1] - cy) / fy
        r2 = mx * mx + my * my
        mz, valid = _unified_mz(alpha, r2)
        q = mz * mz + (1 - xi * xi) * r2
        qok = q > 0
        valid = valid & qok
        k = (mz * xi + safe_sqrt(q, qok)) / (mz * mz + r2).clamp_min(torch.finfo(uv.dtype).tiny)
        rays = torch.stack([k * mx, k * my, k * mz - xi], -1)
        rays_n = safe_norm(rays)
        valid = valid & torch.isfinite(rays).all(-1) & (rays[..., 2] > -_ds_w2(xi, alpha) * rays_n)
        return _unit(rays, valid), valid
