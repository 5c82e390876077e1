r"""Camera resection: a camera's intrinsics and pose from 3D points and their pixels.

Given points :math:`X_i` in some body frame B (a headset, a rig) and the pixels :math:`p_i` a
camera saw them at, :func:`resect` finds the camera's pose :math:`T_{cam,B} = [R \mid t]` and
the parameters of a central camera model (Fisheye624 by default) that minimise the reprojection
error :math:`\sum_i \lVert \pi(R X_i + t) - p_i \rVert^2`. This is how a dataset that publishes
its cameras' projections but not their calibration (EgoBody3M) is given cameras.

**Initial guess, linear.** Every radial model maps a point to a pixel in the direction of its
camera-frame :math:`(x, y)` from the centre :math:`(c_x, c_y)` (the radial alignment constraint):

.. math::
    (u - c_x)\,(r_2 \cdot X + t_2) - (v - c_y)\,(r_1 \cdot X + t_1) = 0.

* With the points' camera depths :math:`z_i = r_3 \cdot X_i + t_3` known (``depth``), the
  optical axis :math:`r_3` and :math:`t_3` are a linear least-squares fit, and writing
  :math:`r_1 = \cos\psi\, a + \sin\psi\, b`, :math:`r_2 = r_3 \times r_1` (``a``, ``b`` any
  basis of the plane normal to :math:`r_3`) makes the constraint linear and homogeneous in
  :math:`(\cos\psi, \sin\psi, t_1, t_2, c_x \sin\psi + c_y \cos\psi,
  c_y \sin\psi - c_x \cos\psi, c_y t_1 - c_x t_2)`, the centre included: one SVD.
* Without depths, the centre is taken at the image's middle and the constraint is linear and
  homogeneous in :math:`(r_1, r_2, t_1, t_2)` (Tsai's radial alignment); the two rows are made
  orthonormal, :math:`r_3 = r_1 \times r_2`, and :math:`t_3` is the value that best fits an
  equidistant lens :math:`\rho = f \theta` (a 1-D search).

The focal length starts from that equidistant fit and the distortion at zero.

**Refinement.** Levenberg-Marquardt (``scipy.optimize.least_squares``) over a rotation update
(axis-angle about the initial :math:`R`), :math:`t` and every model parameter, in float64, with
the Jacobian from forward-mode autodiff through the model's own ``project`` (``torch.func.jacfwd``).
It runs in stages, the lens first as an equidistant one, then with all its terms, so that the
high-order terms start near their optimum.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

from egogeom.cameras.base import CameraModel
from egogeom.cameras.fisheye624 import Fisheye624

__all__ = ["Resection", "resect"]

F64 = torch.float64


@dataclasses.dataclass(frozen=True)
class Resection:
    """What :func:`resect` found.

    Attributes:
        camera: the fitted camera (float64).
        T_cam_body: ``(4, 4)`` float64, body-frame points -> camera frame.
        rms_px, max_px: reprojection error over the points used.
        n_points: how many points were used.
    """

    camera: CameraModel
    T_cam_body: np.ndarray
    rms_px: float
    max_px: float
    n_points: int


def _as_points(name: str, value: Any, shape_tail: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value.detach().cpu() if isinstance(value, Tensor) else value, dtype=np.float64)
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail:
        raise ValueError(f"resect: {name} must have shape (M, {', '.join(map(str, shape_tail))})")
    if not np.isfinite(arr).all():
        raise ValueError(f"resect: {name} holds NaN or inf")
    return arr


def _plane_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([0.0, 1.0, 0.0]) if abs(axis[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    a = np.cross(axis, helper)
    a /= np.linalg.norm(a)
    return a, np.cross(axis, a)


def _null_vector(M: np.ndarray) -> np.ndarray:
    scale = np.linalg.norm(M, axis=0)
    scale[scale == 0] = 1.0
    return np.linalg.svd(M / scale)[2][-1] / scale


def _init_with_depth(
    X: np.ndarray, uv: np.ndarray, depth: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, float]:
    sol = np.linalg.lstsq(np.c_[X, np.ones(len(X))], depth, rcond=None)[0]
    norm = float(np.linalg.norm(sol[:3]))
    r3, t3 = sol[:3] / norm, sol[3] / norm
    a, b = _plane_basis(r3)
    al, be = X @ a, X @ b
    u, v = uv.T
    w = _null_vector(np.c_[u * be - v * al, -u * al - v * be, u, -v, al, be, np.ones_like(u)])
    w = w / math.hypot(w[0], w[1])
    c, s = w[0], w[1]
    cx, cy = s * w[4] - c * w[5], c * w[4] + s * w[5]  # unchanged by the null vector's sign
    if np.mean(np.sign(c * al + s * be + w[3]) * np.sign(u - cx)) < 0:
        w = -w  # x must point where u grows
        c, s = w[0], w[1]
    R = np.stack([c * a + s * b, c * b - s * a, r3])
    return R, np.array([w[3], w[2], t3]), cx, cy


def _equidistant_cost(X: np.ndarray, uv: np.ndarray, R: np.ndarray, t: np.ndarray, cx, cy):
    pc = X @ R.T + t
    theta = np.arctan2(np.hypot(pc[:, 0], pc[:, 1]), pc[:, 2])
    rho = np.hypot(uv[:, 0] - cx, uv[:, 1] - cy)
    f = float(theta @ rho / max(float(theta @ theta), 1e-300))
    return float(((rho - f * theta) ** 2).sum()), f


def _init_without_depth(
    X: np.ndarray, uv: np.ndarray, cx: float, cy: float
) -> tuple[np.ndarray, np.ndarray, float, float]:
    du, dv = uv[:, 0] - cx, uv[:, 1] - cy
    w = _null_vector(np.c_[-dv[:, None] * X, du[:, None] * X, -dv, du])
    r1, r2, t1, t2 = w[:3], w[3:6], w[6], w[7]
    U, S, Vt = np.linalg.svd(np.stack([r1, r2]), full_matrices=False)
    scale = S.mean()
    r1, r2 = U @ Vt  # the nearest orthonormal pair
    r1, r2, t1, t2 = r1, r2, t1 / scale, t2 / scale
    if np.mean(np.sign(X @ r1 + t1) * np.sign(du)) < 0:  # the null vector's sign
        r1, r2, t1, t2 = -r1, -r2, -t1, -t2
    R = np.stack([r1, r2, np.cross(r1, r2)])
    extent = float(np.ptp(X, axis=0).max()) + float(np.abs(X).max())
    grid = np.linspace(-extent, extent, 401)
    costs = [_equidistant_cost(X, uv, R, np.array([t1, t2, g]), cx, cy)[0] for g in grid]
    return R, np.array([t1, t2, grid[int(np.argmin(costs))]]), cx, cy


def _rotation(w: Tensor) -> Tensor:
    """Axis-angle (3,) -> (3, 3), smooth at 0 (series for small angles)."""
    th2 = (w * w).sum()
    small = th2 < 1e-12
    th2s = torch.where(small, torch.ones_like(th2), th2)
    th = torch.sqrt(th2s)
    A = torch.where(small, 1 - th2 / 6, torch.sin(th) / th)
    B = torch.where(small, 0.5 - th2 / 24, (1 - torch.cos(th)) / th2s)
    z = torch.zeros_like(w[0])
    K = torch.stack(
        [
            torch.stack([z, -w[2], w[1]]),
            torch.stack([w[2], z, -w[0]]),
            torch.stack([-w[1], w[0], z]),
        ]
    )
    return torch.eye(3, dtype=w.dtype) + A * K + B * (K @ K)


def resect(
    points: Any,
    uv: Any,
    *,
    width: int,
    height: int,
    depth: Any | None = None,
    model: type[CameraModel] = Fisheye624,
    max_iter: int = 200,
) -> Resection:
    """Fits a camera's intrinsics and its pose ``T_cam_body`` to points and their pixels.

    Args:
        points: ``(M, 3)`` points in the body frame, inside the lens's field of view (which may
            pass 90 deg: points behind the image plane are fine).
        uv: ``(M, 2)`` their pixels (OpenCV centre convention).
        width, height: the image size (the centre's first guess without ``depth``).
        depth: ``(M,)`` the points' camera-frame z when known, in any unit (it makes the optical
            axis a linear fit; EgoBody3M stores it in cm).
        model: :class:`Fisheye624` (6 radial, 2 tangential, 4 thin-prism terms) or
            :class:`~egogeom.cameras.KannalaBrandt`.
        max_iter: Levenberg-Marquardt evaluations per stage.

    Returns:
        the camera, ``T_cam_body`` and the reprojection error (:class:`Resection`).

    Raises:
        ValueError: bad shapes or values, fewer than 12 points, or an unsupported model.
    """
    from scipy.optimize import least_squares

    from egogeom.cameras.kannala_brandt import KannalaBrandt

    X = _as_points("points", points, (3,))
    p = _as_points("uv", uv, (2,))
    if len(X) != len(p):
        raise ValueError(f"resect: {len(X)} points but {len(p)} pixels")
    if len(X) < 12:
        raise ValueError(f"resect: needs at least 12 points, got {len(X)}")
    if model not in (Fisheye624, KannalaBrandt):
        raise ValueError(f"resect: model must be Fisheye624 or KannalaBrandt, got {model!r}")
    if depth is None:
        R0, t0, cx, cy = _init_without_depth(X, p, (width - 1) / 2, (height - 1) / 2)
    else:
        z = _as_points("depth", np.asarray(depth)[:, None], (1,))[:, 0]
        if len(z) != len(X):
            raise ValueError(f"resect: depth must have shape ({len(X)},), got {len(z)} values")
        R0, t0, cx, cy = _init_with_depth(X, p, z)
    f = _equidistant_cost(X, p, R0, t0, cx, cy)[1]

    n_k = 6 if model is Fisheye624 else 4
    Xt, pt, R0t = (torch.from_numpy(a) for a in (X, p, R0))

    def camera(x: Tensor) -> CameraModel:
        k = x[10 : 10 + n_k]
        if model is Fisheye624:
            extra = {"p": x[16:18], "s": x[18:22]}
        else:
            extra = {"skew": torch.zeros((), dtype=F64)}
        return model(fx=x[6], fy=x[7], cx=x[8], cy=x[9], k=k, width=width, height=height, **extra)

    def residual(x: Tensor) -> Tensor:
        pc = Xt @ (_rotation(x[:3]) @ R0t).T + x[3:6]
        out, _ = camera(x).project(pc)
        return (out - pt).reshape(-1)

    n = 10 + n_k + (6 if model is Fisheye624 else 0)
    x = np.zeros(n)
    x[3:10] = [*t0, f, f, cx, cy]
    jac = torch.func.jacfwd(residual)
    for free in (10, n):  # the equidistant lens first, then every term

        def fun(y: np.ndarray, free: int = free) -> np.ndarray:
            full = np.concatenate([y, x[free:]])
            try:
                with torch.no_grad():
                    return residual(torch.from_numpy(full)).numpy()
            except ValueError:  # parameters the model refuses (e.g. a focal length <= 0)
                return np.full(2 * len(X), 1e6)

        def dfun(y: np.ndarray, free: int = free) -> np.ndarray:
            full = torch.from_numpy(np.concatenate([y, x[free:]]))
            try:
                return jac(full).numpy()[:, :free]
            except ValueError:
                return np.zeros((2 * len(X), free))

        fit = least_squares(fun, x[:free], jac=dfun, method="lm", max_nfev=max_iter)
        x[:free] = fit.x
    xt = torch.from_numpy(x)
    with torch.no_grad():
        err = residual(xt).reshape(-1, 2).norm(dim=-1).numpy()
    T = np.eye(4)
    T[:3, :3] = (_rotation(xt[:3]) @ R0t).numpy()
    T[:3, 3] = x[3:6]
    return Resection(
        camera=camera(xt),
        T_cam_body=T,
        rms_px=float(np.sqrt((err**2).mean())),
        max_px=float(err.max()),
        n_points=len(X),
    )
