r"""Scaramuzza's omnidirectional model (OCamCalib) as EgoCap, Mo2Cap2, EgoPW, SceneEgo, EgoWholeBody
and UnrealEgo ship it.

Frames. OCamCalib's toolbox works in a frame whose z axis points *out of* the scene (its
cam2world polynomial has a negative constant term ``a0``), with x along the image row and y along
the column. The egocentric datasets' code instead uses x = image column (right), y = image row
(down) and flips z, so that z points into the scene. That is exactly the z-forward camera frame
of this library, so no further axis change is needed; in it:

* **world2cam** (:meth:`OCam.project`): elevation
  :math:`\vartheta = \operatorname{atan2}(-z, \lVert(x, y)\rVert)`
  (:math:`-\pi/2` on the optical axis, 0 at 90 degrees off-axis), pixel radius
  :math:`\rho = \sum_i b_i \vartheta^i` (``poly_w2c``, ascending powers), then
  :math:`q = \rho\,(x, y) / \lVert(x, y)\rVert` and :math:`(u, v) = A q + (x_c, y_c)`.
* **cam2world** (:meth:`OCam.unproject`): :math:`q = A^{-1}((u, v) - (x_c, y_c))`,
  :math:`\rho = \lVert q\rVert`, ray :math:`\propto (q_x, q_y, -\sum_i a_i \rho^i)` (``poly_c2w``,
  ascending powers, :math:`a_0 < 0`), normalised.

:math:`A = [[c, d], [e, 1]]` is OCamCalib's affine (stretch) term. The datasets' code reads
``affine`` but never applies it; we apply it in both directions (with the identity it changes
nothing, and typical calibrations have c ~ 1, d, e ~ 1e-4).

The two polynomials are fitted separately by the toolbox, so ``unproject(project(p))`` is not
exact: :meth:`OCam.round_trip_residual` reports the largest angular error over the image circle.

Validity: unproject requires :math:`\rho \le` ``radius`` (the image circle, in the undistorted
:math:`q` plane); project requires the angle from the optical axis to be at most
:attr:`OCam.theta_max`, the angle of the cam2world ray at :math:`\rho =` ``radius``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from typing import Any

import torch
from torch import Tensor

from egogeom._checks import as_tensor, check_finite
from egogeom.atomic import atomic_write_text
from egogeom.cameras.base import CameraModel, register_model
from egogeom.cameras.compiled import kernel

__all__ = ["OCam", "ocam_project", "ocam_unproject", "polyval"]


# ---------------------------------------------------------------------------------- functional core
def polyval(coeffs: Tensor, x: Tensor) -> Tensor:
    """``sum_i coeffs[..., i] x^i`` by Horner's rule.

    Args:
        coeffs: ``(*batch, n)`` ascending coefficients; x: ``(*batch, N)`` (batch dims broadcast).
    """
    out = torch.zeros_like(x) + coeffs[..., -1:]
    for i in range(coeffs.shape[-1] - 2, -1, -1):
        out = out * x + coeffs[..., i : i + 1]
    return out


def _poly_derivative(coeffs: Tensor) -> Tensor:
    n = coeffs.shape[-1]
    if n == 1:
        return torch.zeros_like(coeffs)
    powers = torch.arange(1, n, dtype=coeffs.dtype, device=coeffs.device)
    return coeffs[..., 1:] * powers


def _axis_eps(dtype: torch.dtype) -> float:
    # Below this angle (rad) the projection uses its first-order form: rho / r is 0 / 0 on the axis.
    return math.sqrt(torch.finfo(dtype).eps)


def ocam_project(
    points: Tensor,
    xc: Tensor,
    yc: Tensor,
    c: Tensor,
    d: Tensor,
    e: Tensor,
    poly_w2c: Tensor,
    theta_max: Tensor,
) -> tuple[Tensor, Tensor]:
    """OCamCalib world2cam in the z-forward frame (see the module docstring).

    Args:
        points: ``(..., N, 3)``; xc, yc, c, d, e, theta_max: ``(*batch,)``;
        poly_w2c: ``(*batch, m)``.

    Returns:
        uv ``(..., N, 2)`` and valid ``(..., N)`` (not the origin, angle <= theta_max).
    """
    x, y, z = (t.contiguous() for t in points.unbind(-1))  # strided planes cost passes each
    return _ocam_project_planes(x, y, z, xc, yc, c, d, e, poly_w2c, theta_max)


@kernel
def _ocam_project_planes(
    x: Tensor, y: Tensor, z: Tensor, xc: Tensor, yc: Tensor, c: Tensor, d: Tensor, e: Tensor,
    poly_w2c: Tensor, theta_max: Tensor,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """:func:`ocam_project` on coordinate planes ``(..., N)``; compiled on request."""
    xc, yc, c, d, e, theta_max = (p[..., None] for p in (xc, yc, c, d, e, theta_max))
    norm2 = x * x + y * y + z * z
    nonzero = norm2 > 0
    # the origin becomes the axis point, keeping atan2 and the norms away from 0 / 0
    x, y, z = (
        torch.where(nonzero, x, 0.0),
        torch.where(nonzero, y, 0.0),
        torch.where(nonzero, z, 1.0),
    )
    r2 = x * x + y * y
    norm = torch.sqrt(torch.where(nonzero, norm2, 1.0))
    near = r2 <= (_axis_eps(x.dtype) * norm) ** 2
    r = torch.sqrt(torch.where(near, 1.0, r2))
    elevation = torch.atan2(-z, torch.where(near, 0.0, r))
    rho = polyval(poly_w2c, elevation)
    # Near the axis rho ~ W2C'(-pi/2) * phi with phi ~ r / |p|, so rho / r ~ W2C'(-pi/2) / |p|.
    slope = polyval(_poly_derivative(poly_w2c), torch.full_like(elevation[..., :1], -math.pi / 2))
    scale = torch.where(near & (z > 0), slope / norm, rho / r)
    qx, qy = x * scale, y * scale
    valid = nonzero & (torch.atan2(torch.sqrt(r2), z) <= theta_max)
    u = torch.where(valid, c * qx + d * qy + xc, 0.0)
    v = torch.where(valid, e * qx + qy + yc, 0.0)
    return torch.stack([u, v], -1), valid


def ocam_unproject(
    uv: Tensor,
    xc: Tensor,
    yc: Tensor,
    c: Tensor,
    d: Tensor,
    e: Tensor,
    poly_c2w: Tensor,
    radius: Tensor,
) -> tuple[Tensor, Tensor]:
    """OCamCalib cam2world: unit rays ``(..., N, 3)`` and valid ``(..., N)`` (rho <= radius)."""
    u, v = (t.contiguous() for t in uv.unbind(-1))
    return _ocam_unproject_planes(u, v, xc, yc, c, d, e, poly_c2w, radius)


@kernel
def _ocam_unproject_planes(
    u: Tensor, v: Tensor, xc: Tensor, yc: Tensor, c: Tensor, d: Tensor, e: Tensor,
    poly_c2w: Tensor, radius: Tensor,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """:func:`ocam_unproject` on pixel planes ``(..., N)``; compiled on request."""
    xc, yc, c, d, e, radius = (p[..., None] for p in (xc, yc, c, d, e, radius))
    du, dv = u - xc, v - yc
    det = c - d * e
    qx = (du - d * dv) / det
    qy = (c * dv - e * du) / det
    rho2 = qx * qx + qy * qy
    pos = rho2 > 0
    rho = torch.where(pos, torch.sqrt(torch.where(pos, rho2, 1.0)), 0.0)
    qz = -polyval(poly_c2w, rho)  # the unnormalised cam2world ray (qx, qy, qz)
    n2 = rho2 + qz * qz
    valid = (rho <= radius) & (n2 > 0) & torch.isfinite(n2)
    inv = torch.rsqrt(torch.where(valid, n2, 1.0))
    rays = [torch.where(valid, q * inv, fill) for q, fill in ((qx, 0.0), (qy, 0.0), (qz, 1.0))]
    return torch.stack(rays, -1), valid


# ---------------------------------------------------------------------------------- wrapper
@register_model
@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class OCam(CameraModel):
    """Scaramuzza OCamCalib camera in the egocentric datasets' convention (module docstring).

    Parameters (batch shape ``*batch``): ``xc`` image column and ``yc`` image row of the
    distortion centre (px); affine ``c, d, e`` (A = [[c, d], [e, 1]]); ``poly_c2w`` ``(*batch, n)``
    cam2world coefficients in ascending powers of the pixel radius rho; ``poly_w2c`` ``(*batch, m)``
    world2cam coefficients in ascending powers of the elevation; ``radius`` the image-circle radius
    (px). A batch of cameras shares the polynomial lengths (pad with zeros).
    """

    xc: Tensor
    yc: Tensor
    c: Tensor
    d: Tensor
    e: Tensor
    poly_c2w: Tensor
    poly_w2c: Tensor
    radius: Tensor
    width: int
    height: int

    model = "ocam"
    vector_params = {"poly_c2w": None, "poly_w2c": None}

    def _mirror_changes(self) -> dict[str, Tensor]:
        # u = c qx + d qy + xc, v = e qx + qy + yc with q -> (-qx, qy): d, e change sign
        return {"xc": (self.width - 1) - self.xc, "d": -self.d, "e": -self.e}

    def _validate_params(self) -> None:
        for n, t in self.params().items():
            check_finite(f"OCam.{n}", t)
        if not bool((self.radius > 0).all()):
            raise ValueError(
                f"OCam.radius: expected positive values, got {self.radius.detach().cpu().tolist()}"
            )
        if not bool((self.c - self.d * self.e > 0).all()):
            raise ValueError(
                "OCam: the affine matrix [[c, d], [e, 1]] must have a positive determinant c - d e"
            )
        if not bool((self.poly_c2w[..., 0] < 0).all()):
            raise ValueError(
                "OCam.poly_c2w: the constant term a0 must be negative (OCamCalib's sign: the "
                "optical axis "
                f"ray is (0, 0, -a0)), got {self.poly_c2w[..., 0].detach().cpu().tolist()}"
            )

    @property
    def theta_max(self) -> Tensor:
        """Angle from the optical axis of the cam2world ray at rho = radius."""
        z = -polyval(self.poly_c2w, self.radius[..., None])[..., 0]
        return torch.atan2(self.radius, z)

    def _project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        return ocam_project(
            points, self.xc, self.yc, self.c, self.d, self.e, self.poly_w2c, self.theta_max
        )

    def _unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        return ocam_unproject(
            uv, self.xc, self.yc, self.c, self.d, self.e, self.poly_c2w, self.radius
        )

    def _affine_pixels(self, sx, sy, ox, oy, width, height):
        # diag(sx, sy) A = sy [[c sx/sy, d sx/sy], [e, 1]]: the rho plane scales by sy, so
        # W2C scales by sy and C2W must satisfy C2W'(sy rho) = sy C2W(rho): a_i' = a_i sy^(1 - i).
        k = sx / sy
        powers = torch.arange(self.poly_c2w.shape[-1], dtype=self.dtype, device=self.device)
        return self.replace(
            xc=self.xc * sx + ox, yc=self.yc * sy + oy, c=self.c * k, d=self.d * k, e=self.e,
            poly_c2w=self.poly_c2w * sy[..., None] ** (1 - powers),
            poly_w2c=self.poly_w2c * sy[..., None],
            radius=self.radius * sy, width=width, height=height,
        )  # fmt: skip

    # ------------------------------------------------------------------ diagnostics
    def round_trip_residual(self, n_radii: int = 256, n_angles: int = 64) -> Tensor:
        """``(*batch,)`` largest angle (rad) between a cam2world ray and the cam2world ray of its
        world2cam reprojection, over a polar grid of the image circle (centre and rim included).

        Zero for a self-consistent pair of polynomials; a few 1e-4 rad is typical of toolbox output.
        """
        dev, dt = self.device, self.dtype
        rho = torch.linspace(0.0, 1.0, n_radii, dtype=dt, device=dev)
        ang = torch.arange(n_angles, dtype=dt, device=dev) * (2 * math.pi / n_angles)
        qx = (rho[:, None] * torch.cos(ang)).reshape(-1)
        qy = (rho[:, None] * torch.sin(ang)).reshape(-1)
        qx, qy = qx * self.radius[..., None], qy * self.radius[..., None]
        c, d, e = (p[..., None] for p in (self.c, self.d, self.e))
        uv = torch.stack(
            [c * qx + d * qy + self.xc[..., None], e * qx + qy + self.yc[..., None]], -1
        )
        params = (self.xc, self.yc, self.c, self.d, self.e)
        # no radius or angle cap: the rim may reproject just outside
        no_radius = torch.full_like(self.radius, math.inf)
        rays, _ = ocam_unproject(uv, *params, self.poly_c2w, no_radius)
        no_angle = torch.full_like(self.theta_max, math.pi)
        uv2, _ = ocam_project(rays, *params, self.poly_w2c, no_angle)
        rays2, _ = ocam_unproject(uv2, *params, self.poly_c2w, no_radius)
        cross = torch.linalg.cross(rays, rays2).norm(dim=-1)
        return torch.atan2(cross, (rays * rays2).sum(-1)).amax(-1)

    # ------------------------------------------------------------------ dataset JSON
    @classmethod
    def from_json(
        cls, source: str | os.PathLike[str] | dict[str, Any], dtype: torch.dtype | None = None
    ) -> OCam:
        """Reads a SceneEgo/EgoWholeBody or UnrealEgo calibration (a path or the parsed dict).

        Keys: ``size`` [w, h]; the centre either as ``intrinsic`` (4x4, [0][2] = column xc,
        [1][2] = row yc; SceneEgo/EgoWholeBody) or ``image_center`` [xc, yc] (UnrealEgo);
        ``imageCircleRadius``; ``polynomialC2W`` and ``polynomialW2C`` (ascending powers);
        ``affine`` [c, d, e], or keys ``c``, ``d``, ``e``; when none is present the identity is
        used,
        which is what those datasets' code does (it ignores the affine term). UnrealEgo's images are
        square, so the order of ``size`` does not matter there.
        """
        if isinstance(source, dict):
            data, where = source, "OCam.from_json"
        else:
            where = f"OCam.from_json({os.fspath(source)!r})"
            try:
                with open(source, encoding="utf-8") as f:
                    data = json.load(f)
            except (OSError, json.JSONDecodeError) as err:
                raise ValueError(f"{where}: cannot read calibration JSON: {err}") from err
        if not isinstance(data, dict):
            raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
        missing = [
            k
            for k in ("size", "polynomialC2W", "polynomialW2C", "imageCircleRadius")
            if k not in data
        ]
        if missing:
            raise ValueError(f"{where}: missing keys {missing}")
        dtype = dtype or torch.get_default_dtype()
        if "intrinsic" in data:
            K = as_tensor("intrinsic", data["intrinsic"], dtype=dtype)
            if K.ndim != 2 or K.shape[0] < 2 or K.shape[1] < 3:
                raise ValueError(
                    f"{where}: 'intrinsic' must be a 3x3 or 4x4 matrix, got shape {tuple(K.shape)}"
                )
            xc, yc = K[0, 2], K[1, 2]
        elif "image_center" in data:
            centre = as_tensor("image_center", data["image_center"], dtype=dtype)
            if centre.shape != (2,):
                raise ValueError(
                    f"{where}: 'image_center' must be [xc, yc], got shape {tuple(centre.shape)}"
                )
            xc, yc = centre[0], centre[1]
        else:
            raise ValueError(
                f"{where}: expected 'intrinsic' (SceneEgo/EgoWholeBody) or 'image_center' "
                "(UnrealEgo)"
            )
        if "affine" in data:
            affine = as_tensor("affine", data["affine"], dtype=dtype)
        elif all(k in data for k in ("c", "d", "e")):
            affine = as_tensor("affine", [data["c"], data["d"], data["e"]], dtype=dtype)
        else:
            affine = torch.tensor([1.0, 0.0, 0.0], dtype=dtype)
        if affine.shape != (3,):
            raise ValueError(
                f"{where}: 'affine' must be [c, d, e], got shape {tuple(affine.shape)}"
            )
        size = data["size"]
        if not (isinstance(size, (list, tuple)) and len(size) == 2):
            raise ValueError(f"{where}: 'size' must be [width, height], got {size!r}")
        return cls(
            xc=xc, yc=yc, c=affine[0], d=affine[1], e=affine[2],
            poly_c2w=as_tensor("polynomialC2W", data["polynomialC2W"], dtype=dtype),
            poly_w2c=as_tensor("polynomialW2C", data["polynomialW2C"], dtype=dtype),
            radius=as_tensor("imageCircleRadius", data["imageCircleRadius"], dtype=dtype),
            width=int(size[0]), height=int(size[1]),
        )  # fmt: skip

    def to_json(
        self, path: str | os.PathLike[str] | None = None, name: str = "egogeom"
    ) -> dict[str, Any]:
        """The SceneEgo/EgoWholeBody JSON form (single camera); written to ``path`` when given."""
        if len(self.batch_shape) != 0:
            raise ValueError(
                f"OCam.to_json: expected a single camera, got batch_shape {tuple(self.batch_shape)}"
            )
        K = [
            [1.0, 0.0, float(self.xc), 0.0],
            [0.0, 1.0, float(self.yc), 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
        data = {
            "name": name,
            "size": [self.width, self.height],
            "intrinsic": K,
            "imageCircleRadius": float(self.radius),
            "polynomialC2W": self.poly_c2w.detach().cpu().tolist(),
            "polynomialW2C": self.poly_w2c.detach().cpu().tolist(),
            "affine": [float(self.c), float(self.d), float(self.e)],
        }
        if path is not None:
            atomic_write_text(path, json.dumps(data, indent=2))
        return data
