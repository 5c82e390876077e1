r"""Enhanced unified camera model (EUCM, Khomutenko et al. 2016).

With :math:`d = \sqrt{\beta (x^2 + y^2) + z^2}`:

.. math::
    u = f_x \frac{x}{\alpha d + (1 - \alpha) z} + c_x, \qquad
    v = f_y \frac{y}{\alpha d + (1 - \alpha) z} + c_y, \qquad \alpha \in [0, 1],\ \beta > 0.

Substituting :math:`p' = (\sqrt\beta x, \sqrt\beta y, z)` shows EUCM is the UCM of :math:`p'` with
focal lengths divided by :math:`\sqrt\beta` (so :math:`\beta = 1` is the UCM). Hence, with
:math:`w = \min(\alpha, 1-\alpha)/\max(\alpha, 1-\alpha)`:

* project is valid iff :math:`z > -w d`; on the unit sphere this is
  :math:`\theta < \theta_{max} = \operatorname{atan2}(\sqrt{1 - w^2}, -w\sqrt\beta)`;
* a pixel with :math:`m = ((u - c_x)/f_x, (v - c_y)/f_y)`, :math:`r^2 = \lVert m\rVert^2`
  back-projects iff :math:`1 - (2\alpha - 1)\beta r^2 > 0`, to the ray

.. math::
    \Big(m_x,\; m_y,\;
    \frac{1 - \alpha^2 \beta r^2}{\alpha \sqrt{1 - (2\alpha - 1)\beta r^2} + 1 - \alpha}\Big).
"""

from __future__ import annotations

import dataclasses

import torch
from torch import Tensor

from egogeom._numeric import safe_sqrt
from egogeom.cameras.base import CameraModel, FocalIntrinsics, register_model
from egogeom.cameras.ucm import _check_focal_alpha, _ucm_w, _unified_mz, _unit

__all__ = ["EUCM"]


@register_model
@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class EUCM(FocalIntrinsics, CameraModel):
    """Enhanced unified camera model; ``alpha`` in [0, 1], ``beta`` > 0."""

    fx: Tensor
    fy: Tensor
    cx: Tensor
    cy: Tensor
    alpha: Tensor
    beta: Tensor
    width: int
    height: int

    model = "eucm"

    def _validate_params(self) -> None:
        _check_focal_alpha("EUCM", self.fx, self.fy, self.alpha)
        if not bool((self.beta > 0).all()):
            raise ValueError(
                f"EUCM.beta: expected positive values, got {self.beta.detach().cpu().tolist()}"
            )

    @property
    def theta_max(self) -> Tensor:
        w = _ucm_w(self.alpha)
        s2 = 1 - w * w
        return torch.atan2(safe_sqrt(s2, s2 > 0), -w * torch.sqrt(self.beta))

    def _project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        x, y, z = points.unbind(-1)
        fx, fy, cx, cy, alpha, beta = (
            p[..., None] for p in (self.fx, self.fy, self.cx, self.cy, self.alpha, self.beta)
        )
        d2 = beta * (x * x + y * y) + z * z
        d = safe_sqrt(d2, d2 > 0)
        valid = z > -_ucm_w(alpha) * d  # false at the origin
        den = alpha * d + (1 - alpha) * z
        den = torch.where(valid, den, torch.ones_like(den))
        uv = torch.stack([fx * x / den + cx, fy * y / den + cy], -1)
        return torch.where(valid[..., None], uv, torch.zeros_like(uv)), valid

    def _unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        fx, fy, cx, cy, alpha, beta = (
            p[..., None] for p in (self.fx, self.fy, self.cx, self.cy, self.alpha, self.beta)
        )
        mx = (uv[..., 0] - cx) / fx
        my = (uv[..., 1] - cy) / fy
        mz, valid = _unified_mz(alpha, beta * (mx * mx + my * my))
        rays = torch.stack([mx, my, mz], -1)
        valid = valid & torch.isfinite(rays).all(-1)
        return _unit(rays, valid), valid
