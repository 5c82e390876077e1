"""Kannala-Brandt fisheye camera (OpenCV ``cv2.fisheye``, the FRAME dataset's model).

Forward (atan2 form, exact at every angle, also past 90 and 180 degrees)::

    theta = atan2(r, z),  r = |(x, y)|
    d(theta) = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    (mx, my) = d / r * (x, y)
    u = fx mx + skew my + cx,  v = fy my + cy

Inverse: ``my = (v - cy) / fy``, ``mx = (u - cx - skew my) / fx``, ``theta_d = |m|``; solve
``d(theta) = theta_d`` on ``[0, theta_max]`` and return the unit ray
``(sin(theta) m / theta_d, cos(theta))``.

``theta_max`` is the smaller of the given ``theta_limit`` and the first angle in ``(0, pi]`` where
``d'(theta) = 0`` (past it the model folds back and is not invertible). It is computed once per
camera, without host syncs, and cached with ``d(theta_max)`` and a table of the inverse that
brackets and seeds the Newton solver.

Gradients of the inverse follow the implicit function theorem: the root is found without
autograd, then one differentiable Newton step from the detached root,
``theta = theta* - (d(theta*) - theta_d) / d'(theta*)`` (``d'`` detached), gives exactly
``dtheta/dtheta_d = 1 / d'`` and ``dtheta/dk = -(dd/dk) / d'``; the iterations are never unrolled.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from egogeom._checks import as_tensor, check_floating, check_trailing
from egogeom.cameras.base import CameraModel, FocalIntrinsics, register_model
from egogeom.cameras.compiled import kernel

__all__ = [
    "KannalaBrandt",
    "equidistant",
    "kb_distort",
    "kb_distort_derivative",
    "kb_theta_max",
    "kb_inverse_table",
    "kb_project",
    "kb_unproject",
    "kb_unproject_fixed_point",
]

# Samples of d'(theta) on (0, pi] to find its first root, then bisection steps to refine it.
_ROOT_SAMPLES = 2048
_ROOT_BISECTIONS = 40
# Table of the inverse, uniform in w = sqrt(1 - theta_d / d_max), that brackets and seeds Newton.
_TABLE_SIZE = 1024
_TABLE_BISECTIONS = 20
_TABLE_NEWTON = 3
# Newton steps after the seed (the final differentiable step comes on top). On lenses whose d'
# nearly vanishes inside the field of view (0.02-0.05 near 100-115 deg for k = (-0.08, -0.0195,
# 0.0036, 0), at the edge of the tests' lens range) the table's seed is poor there: float32 with
# one step left 5.4e-4 rad and float64 with two 1.3e-9 rad; with two and three steps every corner
# lens of that range is within half of its tolerance (tests/test_cameras_kannala_brandt.py).
_NEWTON_STEPS = {torch.float16: 1, torch.bfloat16: 1, torch.float32: 2, torch.float64: 3}


# ---------------------------------------------------------------------------------- functional core
def _generic_only() -> bool:
    """Inside a torch.func transform (which a custom autograd node would have to support) or
    while torch.compile / torch.export trace (where the fast paths' data-dependent branches on
    ``aminmax`` cannot be guarded): the generic, branch-free path is taken there."""
    if torch.compiler.is_compiling():
        return True
    active = getattr(torch._C, "_are_functorch_transforms_active", None)
    return bool(active()) if active is not None else False


def _all_finite(t: Tensor) -> bool:
    """Every entry finite, in one reduction (NaN propagates through ``aminmax``)."""
    if t.numel() == 0:
        return True
    lo, hi = torch.aminmax(t.detach())
    return bool(torch.isfinite(lo) & torch.isfinite(hi))


def kb_distort(theta: Tensor, k: Tensor) -> Tensor:
    """``d(theta) = theta (1 + k1 t^2 + k2 t^4 + k3 t^6 + k4 t^8)``.

    Args:
        theta: ``(..., N)`` angles; k: ``(..., 4)`` coefficients (leading dims broadcast).
    """
    k1, k2, k3, k4 = (c[..., None] for c in k.unbind(-1))
    t2 = theta * theta
    return theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))


def kb_distort_derivative(theta: Tensor, k: Tensor) -> Tensor:
    """``d'(theta) = 1 + 3 k1 t^2 + 5 k2 t^4 + 7 k3 t^6 + 9 k4 t^8``; as :func:`kb_distort`."""
    k1, k2, k3, k4 = (c[..., None] for c in k.unbind(-1))
    t2 = theta * theta
    return 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * (9 * k4))))


def first_fold(
    derivative: Callable[[Tensor, Tensor], Tensor],
    k: Tensor,
    theta_limit: Tensor | float = math.pi,
) -> Tensor:
    """``(*batch,)`` min(theta_limit, first root in (0, pi] of ``derivative(theta, k)``); pi
    when it stays positive on (0, pi]: the angle past which a radial polynomial folds back.

    Vectorized and sync-free: dense samples locate the first sign change, then bisection refines
    it. Works in float64 and returns ``k``'s dtype; no gradient.

    Args:
        derivative: ``(theta (..., N), k (..., n)) -> (..., N)`` the polynomial's derivative.
        k: ``(*batch, n)`` coefficients; theta_limit: ``(*batch,)`` or a float.
    """
    with torch.no_grad():
        k64 = k.detach().to(torch.float64)
        grid = torch.linspace(
            0.0, math.pi, _ROOT_SAMPLES + 1, dtype=torch.float64, device=k.device
        )[1:]
        grid = grid.expand(*k64.shape[:-1], _ROOT_SAMPLES)
        bad = derivative(grid, k64) <= 0
        any_bad = bad.any(-1)
        first = bad.to(torch.uint8).argmax(-1)  # index of the first sample with d' <= 0
        step = math.pi / _ROOT_SAMPLES
        hi = (first.to(torch.float64) + 1) * step
        lo = hi - step
        for _ in range(_ROOT_BISECTIONS):  # fixed count: no data-dependent control flow
            mid = 0.5 * (lo + hi)
            neg = derivative(mid[..., None], k64)[..., 0] <= 0
            hi = torch.where(neg, mid, hi)
            lo = torch.where(neg, lo, mid)
        root = torch.where(any_bad, lo, torch.full_like(lo, math.pi))
        limit = torch.as_tensor(theta_limit, dtype=torch.float64, device=k.device)
        return torch.minimum(root, limit).to(k.dtype)


def kb_theta_max(k: Tensor, theta_limit: Tensor | float = math.pi) -> Tensor:
    """``(*batch,)`` min(theta_limit, first root of d' in (0, pi]); pi when d' > 0 on (0, pi]
    (:func:`first_fold` of :func:`kb_distort_derivative`).

    Args:
        k: ``(*batch, 4)`` coefficients; theta_limit: ``(*batch,)`` or a float.
    """
    return first_fold(kb_distort_derivative, k, theta_limit)


def unit_ray(mx: Tensor, my: Tensor, theta: Tensor, radial: Tensor, valid: Tensor) -> Tensor:
    """``(sin(theta) m / |m|, cos(theta))`` for a radial model ``|m| = theta radial(theta)``.

    ``sin(theta) / |m| = sinc(theta) / radial(theta)`` at the root, smooth through ``m = 0``;
    ``(0, 0, 1)`` where not ``valid``. All arguments ``(..., N)``; returns ``(..., N, 3)``.
    """
    factor = torch.where(valid, torch.sinc(theta * (1 / math.pi)) / radial, 0.0)
    cz = torch.where(valid, torch.cos(theta), 1.0)
    return torch.stack([mx * factor, my * factor, cz], -1)


def kb_inverse_table(
    k: Tensor, theta_max: Tensor, size: int = _TABLE_SIZE
) -> tuple[Tensor, Tensor]:
    """Inverse of ``d`` on ``size`` uniform nodes of ``w = sqrt(1 - theta_d / d_max)`` in [0, 1].

    ``d`` is increasing on ``[0, theta_max]``, so consecutive nodes bracket every root; ``theta(w)``
    is smooth even where ``d'(theta_max) = 0`` (``theta_d`` has a square-root singularity there),
    so linear interpolation in ``w`` is an accurate seed everywhere. Float64 bisection, no
    gradient, sync-free.

    Returns:
        d_max ``(*batch,)`` and table ``(*batch, size)`` (theta at node ``i``, where
        ``w = i / (size - 1)``), in ``k``'s dtype.
    """
    with torch.no_grad():
        k64 = k.detach().to(torch.float64)
        tmax = theta_max.detach().to(torch.float64)[..., None]
        dmax = kb_distort(tmax, k64)
        w = torch.linspace(0.0, 1.0, size, dtype=torch.float64, device=k.device)
        target = dmax * (1 - w * w)
        lo = torch.zeros_like(target)
        hi = tmax.expand_as(target)
        for _ in range(_TABLE_BISECTIONS):
            mid = 0.5 * (lo + hi)
            above = kb_distort(mid, k64) > target
            hi = torch.where(above, mid, hi)
            lo = torch.where(above, lo, mid)
        table = 0.5 * (lo + hi)
        for _ in range(_TABLE_NEWTON):  # polish inside the (tight) bracket
            dp = kb_distort_derivative(table, k64)
            step = (kb_distort(table, k64) - target) / torch.where(dp > 0, dp, 1.0)
            table = torch.minimum(torch.maximum(table - step, lo), hi)
        table[..., 0] = tmax[..., 0]
        table[..., -1] = 0.0
        return dmax[..., 0].to(k.dtype), table.to(k.dtype)


def _coefs(k: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``(*batch, 4)`` -> four ``(*batch, 1)`` tensors that broadcast against ``(..., N)``."""
    k1, k2, k3, k4 = k[..., None, :].unbind(-1)
    return k1, k2, k3, k4


def _poly(t2: Tensor, k1: Tensor, k2: Tensor, k3: Tensor, k4: Tensor) -> Tensor:
    """``1 + k1 t2 + k2 t2^2 + k3 t2^3 + k4 t2^4`` by fused Horner steps."""
    p = torch.addcmul(k3, t2, k4)
    p = torch.addcmul(k2, t2, p)
    p = torch.addcmul(k1, t2, p)
    return torch.addcmul(torch.ones_like(k1), t2, p)


def kb_project(
    points: Tensor,
    fx: Tensor,
    fy: Tensor,
    cx: Tensor,
    cy: Tensor,
    skew: Tensor,
    k: Tensor,
    theta_max: Tensor,
) -> tuple[Tensor, Tensor]:
    """Kannala-Brandt projection kernel.

    ``theta / r`` is evaluated at ``r_c^2 = r^2 + eps^2 z^2 + tiny`` (``eps`` the dtype's epsilon):
    it is an even, smooth function of ``r``, so the shift changes values by a relative ``eps^2 / 3``
    (below rounding) while keeping ``atan2(r_c, z) / r_c`` and its gradient finite on the optical
    axis, where the gradient keeps its true value ``f / z`` (no series branch, no ``where``).

    Args:
        points: ``(..., N, 3)``; fx, fy, cx, cy, skew, theta_max: ``(*batch,)``; k: ``(*batch, 4)``.

    Returns:
        uv ``(..., N, 2)`` (zeros where invalid), valid ``(..., N)``.
    """
    info = torch.finfo(points.dtype)
    x, y, z = points.unbind(-1)
    tiny = torch.tensor(info.tiny, dtype=points.dtype, device=points.device)
    r2 = torch.addcmul(torch.addcmul(tiny, x, x), y, y)  # r^2 + tiny
    rc2 = torch.addcmul(r2, z, z, value=info.eps * info.eps)
    r = torch.sqrt(rc2)
    theta = torch.atan2(r, z)
    s = theta / r  # theta / r, smooth through r = 0
    k1, k2, k3, k4 = _coefs(k)
    scale = s * _poly(theta * theta, k1, k2, k3, k4)  # d / r
    # Invalid past theta_max, at the camera centre and exactly behind it (r = 0, z <= 0).
    valid = (theta <= theta_max[..., None]) & (torch.maximum(r2, z) > tiny)
    f2 = torch.stack([fx, fy], -1)[..., None, :]
    c2 = torch.stack([cx, cy], -1)[..., None, :]
    m = points[..., :2] * scale[..., None]
    uv = torch.addcmul(c2, m, f2)
    uv[..., 0].addcmul_(m[..., 1], skew[..., None])  # skew: u += K[0, 1] my
    return torch.where(valid[..., None], uv, 0.0), valid


def _newton_safe(
    th: Tensor,
    lo: Tensor,
    hi: Tensor,
    neg_td: Tensor,
    ks: tuple[Tensor, ...],
    dks: tuple[Tensor, ...],
) -> tuple[Tensor, Tensor, Tensor]:
    """One safeguarded Newton step on ``d(theta) - theta_d``: bisect when it leaves ``[lo, hi]``."""
    t2 = th * th
    f = torch.addcmul(neg_td, th, _poly(t2, *ks))
    dp = _poly(t2, *dks)
    above = f > 0
    hi = torch.where(above, th, hi)
    lo = torch.where(above, lo, th)
    new = torch.addcdiv(th, f, dp, value=-1.0)
    inside = (new >= lo) & (new <= hi)  # False for NaN/inf from d' = 0
    return torch.where(inside, new, 0.5 * (lo + hi)), lo, hi


def kb_unproject(
    uv: Tensor,
    fx: Tensor,
    fy: Tensor,
    cx: Tensor,
    cy: Tensor,
    skew: Tensor,
    k: Tensor,
    theta_max: Tensor,
    d_max: Tensor,
    table: Tensor,
    newton_steps: int | None = None,
) -> tuple[Tensor, Tensor]:
    """Kannala-Brandt back-projection kernel (unit rays), implicit gradients.

    Args:
        uv: ``(..., N, 2)``; fx, fy, cx, cy, skew, theta_max, d_max: ``(*batch,)``;
        k: ``(*batch, 4)``; table: ``(*batch, T)`` inverse table (:func:`kb_inverse_table`);
        newton_steps: safeguarded solver steps before the final differentiable one (default by
        dtype).

    Returns:
        rays ``(..., N, 3)`` (``(0, 0, 1)`` where invalid), valid ``(..., N)``.
    """
    steps = _NEWTON_STEPS.get(uv.dtype, 4) if newton_steps is None else newton_steps
    u, v = (c.contiguous() for c in uv.unbind(-1))  # strided planes cost several passes each
    return _kb_unproject_planes(u, v, fx, fy, cx, cy, skew, k, d_max, table, steps)


@kernel
def _kb_unproject_planes(
    u: Tensor, v: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor, skew: Tensor,
    k: Tensor, d_max: Tensor, table: Tensor, steps: int,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """:func:`kb_unproject` on pixel planes ``(..., N)``; branch-free, compiled on request."""
    info = torch.finfo(u.dtype)
    my = (v - cy[..., None]) / fy[..., None]
    mx = torch.addcmul((u - cx[..., None]) / fx[..., None], my, (skew / fx)[..., None], value=-1.0)
    td2 = torch.addcmul(mx * mx, my, my)
    dm = d_max[..., None]
    # A few ulps of slack so that project(theta_max) unprojects as valid.
    valid = td2 <= dm * dm * (1 + 16 * info.eps)
    # + tiny keeps sqrt's gradient finite at the centre; its effect on theta_d is ~1e-19.
    td = torch.minimum(torch.sqrt(td2 + info.tiny), dm)  # invalid pixels solve at the edge
    n = table.shape[-1]
    with torch.no_grad():
        tdn = td.detach()
        kd = k.detach()
        # Seed and bracket from the table in w = sqrt(1 - theta_d / d_max).
        w = torch.sqrt(torch.clamp(torch.addcmul(torch.ones_like(dm), tdn, -1 / dm), min=0.0))
        pos = w * (n - 1)
        idx = pos.long().clamp_(max=n - 2)
        frac = pos - idx
        lead = torch.broadcast_shapes(idx.shape[:-1], table.shape[:-1])
        idx = idx.expand(*lead, idx.shape[-1])
        tab = table.expand(*lead, n)
        hi = torch.gather(tab, -1, idx)  # theta decreases with w
        lo = torch.gather(tab, -1, idx + 1)
        th = torch.lerp(hi, lo, frac)
        ks = _coefs(kd)
        dks = tuple(c * (2 * i + 3) for i, c in enumerate(ks))
        neg_td = -tdn
        for _ in range(steps):
            th, lo, hi = _newton_safe(th, lo, hi, neg_td, ks, dks)
        dprime = _poly(th * th, *dks)
        dprime = torch.where(dprime > 0, dprime, 1.0)
    # One differentiable Newton step from the detached root: implicit-function gradients
    # (dtheta/dtheta_d = 1/d', dtheta/dk = -(dd/dk)/d'), never back-propagating the iterations.
    k1, k2, k3, k4 = _coefs(k)
    theta = torch.addcdiv(th, th * _poly(th * th, k1, k2, k3, k4) - td, dprime, value=-1.0)
    return unit_ray(mx, my, theta, _poly(theta * theta, k1, k2, k3, k4), valid), valid


def kb_unproject_fixed_point(
    uv: Tensor,
    depth_z: Tensor,
    fx: Tensor,
    fy: Tensor,
    cx: Tensor,
    cy: Tensor,
    skew: Tensor,
    k: Tensor,
    steps: int = 5,
) -> tuple[Tensor, Tensor]:
    """The FRAME reference code's approximate inverse, kept for compatibility with its weights.

    ``theta`` solves ``d(theta) = theta_d`` by the fixed-point steps
    ``theta <- theta_d / (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)`` from
    ``theta = theta_d``, then the point is ``depth_z * (tan(theta) m / theta_d, 1)``: a z-depth
    through the ``z = 1`` plane. It is exact only where the steps have converged and below 90
    degrees; past 90 degrees ``tan`` changes sign and the point lands mirrored in front of the
    camera (``valid`` is False there). :meth:`CameraModel.unproject_depth` with ``kind="z"`` is
    the exact counterpart; ``docs/cameras.md`` measures where the two part.

    Args:
        uv: ``(..., N, 2)`` pixels; depth_z: ``(..., N)`` z-depths.
        fx, fy, cx, cy, skew: ``(*batch,)``; k: ``(*batch, 4)``.
        steps: fixed-point steps (5 in the reference).

    Returns:
        points ``(..., N, 3)``, valid ``(..., N)``: the final angle is below 90 degrees and
        finite, and the depth is positive.
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ValueError(f"steps: expected an integer >= 0, got {steps!r}")
    u, v = uv.unbind(-1)
    my = (v - cy[..., None]) / fy[..., None]
    mx = torch.addcmul((u - cx[..., None]) / fx[..., None], my, (skew / fx)[..., None], value=-1.0)
    theta_d = torch.sqrt(mx * mx + my * my)
    ks = _coefs(k)
    theta = theta_d
    for _ in range(steps):
        theta = theta_d / _poly(theta * theta, *ks)
    # On the axis tan(theta) / theta_d -> 1; the reference switches below 1e-8 likewise.
    on_axis = theta_d <= 1e-8
    scale = torch.where(on_axis, 1.0, torch.tan(theta) / theta_d.clamp_min(1e-8))
    dz, sx, sy = torch.broadcast_tensors(depth_z, scale * mx, scale * my)
    points = torch.stack([dz * sx, dz * sy, dz], -1)
    valid = (theta.abs() < math.pi / 2) & torch.isfinite(points).all(-1) & (dz > 0)
    return points, valid


# ---------------------------------------------------------------------------------- wrapper
@register_model
@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class KannalaBrandt(FocalIntrinsics, CameraModel):
    """Kannala-Brandt / OpenCV fisheye camera, exact past 180 degrees.

    Parameters have the camera's batch shape; ``k`` is ``(*batch, 4)`` = (k1, k2, k3, k4) and
    ``skew`` is ``K[0, 1]`` in pixels. ``theta_limit`` (default pi) caps the valid angle, e.g. at
    the calibrated field of view; the cap actually used is :attr:`theta_max`. See the module
    docstring for the formulas.
    """

    fx: Tensor
    fy: Tensor
    cx: Tensor
    cy: Tensor
    k: Tensor
    skew: Tensor
    width: int
    height: int
    theta_limit: Tensor = math.pi  # type: ignore[assignment]

    model = "kannala_brandt"
    vector_params = {"k": 4}
    derived = {"_theta_max": 0, "_d_max": 0, "_table": 1}
    if TYPE_CHECKING:
        # The derived caches: set by _validate_params (object.__setattr__), never dataclass
        # fields at run time; declared here for the type checker only.
        _theta_max: Tensor = dataclasses.field(init=False)
        _d_max: Tensor = dataclasses.field(init=False)
        _table: Tensor = dataclasses.field(init=False)

    def _validate_params(self) -> None:
        self._check_intrinsics()
        tmax = kb_theta_max(self.k, self.theta_limit)
        d_max, table = kb_inverse_table(self.k, tmax)
        object.__setattr__(self, "_theta_max", tmax)
        object.__setattr__(self, "_d_max", d_max)
        object.__setattr__(self, "_table", table)

    # ------------------------------------------------------------------ constructors / accessors
    @classmethod
    def from_K_d(
        cls, K: Any, d: Any, width: int, height: int, theta_limit: Any = math.pi
    ) -> KannalaBrandt:
        """From ``(..., 3, 3)`` K and ``(..., 4)`` d, as FRAME's ``egocam_*.json`` stores them."""
        K = as_tensor("K", K)
        check_trailing("K", K, (3, 3))
        d = as_tensor("d", d, dtype=K.dtype, device=K.device)
        check_trailing("d", d, (4,))
        return cls(
            fx=K[..., 0, 0],
            fy=K[..., 1, 1],
            cx=K[..., 0, 2],
            cy=K[..., 1, 2],
            k=d,
            skew=K[..., 0, 1],
            width=width,
            height=height,
            theta_limit=theta_limit,
        )

    @property
    def K(self) -> Tensor:
        """``(*batch, 3, 3)`` intrinsic matrix ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``."""
        z, o = torch.zeros_like(self.fx), torch.ones_like(self.fx)
        rows = [
            torch.stack([self.fx, self.skew, self.cx], -1),
            torch.stack([z, self.fy, self.cy], -1),
            torch.stack([z, z, o], -1),
        ]
        return torch.stack(rows, -2)

    @property
    def d(self) -> Tensor:
        """``(*batch, 4)`` distortion coefficients k1..k4 (OpenCV's ``D``)."""
        return self.k

    def to_K_d(self) -> tuple[Tensor, Tensor]:
        """``(K (*batch, 3, 3), d (*batch, 4))``, the inverse of :meth:`from_K_d`."""
        return self.K, self.k

    @property
    def theta_max(self) -> Tensor:
        return self._theta_max

    @property
    def d_max(self) -> Tensor:
        """``(*batch,)`` normalized image-circle radius ``d(theta_max)``."""
        return self._d_max

    # ------------------------------------------------------------------ geometry
    def project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """As :meth:`CameraModel.project`, as one autograd node with a closed-form backward
        (:mod:`egogeom.cameras.kb_fused`; the scaling and non-finite handling folded in)."""
        from egogeom.cameras.kb_fused import kb_project_fused

        if _generic_only():  # vmap / jacfwd / grad / compile: the generic, composable path
            return super().project(points)
        return kb_project_fused(
            self._checked_points(points),
            self.fx, self.fy, self.cx, self.cy, self.skew, self.k, self.theta_max,
        )  # fmt: skip

    def unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        """As :meth:`CameraModel.unproject`; pixels and rays that are all finite (one ``aminmax``
        each says so) skip the generic path's masks, which then change nothing."""
        q = self._checked_pixels(uv)
        if _generic_only() or not _all_finite(q):
            return super().unproject(uv)
        rays, valid = self._unproject(q)
        if not _all_finite(rays):  # a degenerate lens: the generic path masks what it must
            return super().unproject(uv)
        return rays, valid

    def unproject_fixed_point(
        self, uv: Tensor, depth_z: Tensor, steps: int = 5
    ) -> tuple[Tensor, Tensor]:
        """Pixels and z-depths to points by the FRAME reference code's fixed-point inverse
        (:func:`kb_unproject_fixed_point`): for running that code's weights as they were
        trained. Use :meth:`unproject_depth` (``kind="z"`` or ``"range"``) for the exact inverse.

        Args:
            uv: ``(..., N, 2)`` pixels; depth_z: ``(..., N)`` z-depths (broadcast against uv's
                leading dims); steps: fixed-point steps (5 in the reference).

        Returns:
            points ``(..., N, 3)``, valid ``(..., N)``.

        Example:
            >>> import torch
            >>> from egogeom.cameras import equidistant
            >>> cam = equidistant(100.0, 64.0, 64.0, 128, 128)
            >>> p, ok = cam.unproject_fixed_point(torch.tensor([[64.0, 64.0]]), torch.tensor([2.0]))
            >>> p.tolist(), ok.tolist()
            ([[0.0, 0.0, 2.0]], [True])
        """
        q = self._checked_pixels(uv)
        check_floating("depth_z", depth_z)
        depth_z = depth_z.to(q.dtype)
        try:
            torch.broadcast_shapes(depth_z.shape, q.shape[:-1])
        except RuntimeError as err:
            raise ValueError(
                f"depth_z: expected shape (..., {q.shape[-2]}) broadcastable to the pixels' "
                f"{tuple(q.shape[:-1])}, got {tuple(depth_z.shape)}"
            ) from err
        return kb_unproject_fixed_point(
            q, depth_z, self.fx, self.fy, self.cx, self.cy, self.skew, self.k, steps
        )

    def _project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        return kb_project(
            points, self.fx, self.fy, self.cx, self.cy, self.skew, self.k, self.theta_max
        )

    def _unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        return kb_unproject(
            uv,
            self.fx,
            self.fy,
            self.cx,
            self.cy,
            self.skew,
            self.k,
            self.theta_max,
            self._d_max,
            self._table,
        )

    # ------------------------------------------------------------------ conversions
    def to_kornia(self) -> Any:
        """``kornia.sensors.camera.KannalaBrandtK3`` (zero skew, batch shape () or (B,))."""
        from egogeom.cameras.kornia_interop import kb_to_kornia

        return kb_to_kornia(self)

    @classmethod
    def from_kornia(cls, camera: Any, theta_limit: Any = math.pi) -> KannalaBrandt:
        """From ``kornia.sensors.camera.KannalaBrandtK3`` (or ``CameraModel`` wrapping one)."""
        from egogeom.cameras.kornia_interop import kb_from_kornia

        return kb_from_kornia(camera, theta_limit=theta_limit)

    def to_opencv(self) -> tuple[Any, Any]:
        """numpy float64 ``K (*batch, 3, 3)`` and ``D (*batch, 4, 1)`` for ``cv2.fisheye``.

        OpenCV's skew is ``alpha = K[0, 1] / fx``; pass it as ``alpha`` to ``cv2.fisheye``.
        """
        K, d = self.to_K_d()
        return K.detach().cpu().double().numpy(), d.detach().cpu().double().numpy()[..., None]

    @classmethod
    def from_opencv(
        cls, K: Any, D: Any, width: int, height: int, theta_limit: Any = math.pi
    ) -> KannalaBrandt:
        """From ``cv2.fisheye`` arrays: K (..., 3, 3) and D (..., 4), (..., 4, 1) or (..., 1, 4)."""
        K = torch.as_tensor(K, dtype=torch.float64)
        D = torch.as_tensor(D, dtype=torch.float64)
        if D.ndim >= 2 and D.shape[-2:] in ((4, 1), (1, 4)):
            D = D.reshape(*D.shape[:-2], 4)
        return cls.from_K_d(K, D, width, height, theta_limit=theta_limit)


def equidistant(
    f: Any,
    cx: Any,
    cy: Any,
    width: int,
    height: int,
    *,
    fy: Any = None,
    skew: Any = 0.0,
    theta_limit: Any = math.pi,
) -> KannalaBrandt:
    """Equidistant fisheye (``d = theta``): a :class:`KannalaBrandt` with ``k = 0``.

    Args:
        f: focal length in pixels per radian (``fx``, and ``fy`` unless given); ``(*batch,)``.
    """
    f = as_tensor("f", f)
    fy_t = f if fy is None else as_tensor("fy", fy, dtype=f.dtype, device=f.device)
    k = torch.zeros((*f.shape, 4), dtype=f.dtype, device=f.device)
    return KannalaBrandt(
        fx=f,
        fy=fy_t,
        cx=cx,
        cy=cy,
        k=k,
        skew=skew,
        width=width,
        height=height,
        theta_limit=theta_limit,
    )
