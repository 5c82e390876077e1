r"""Kannala-Brandt projection as one autograd node with a closed-form backward.

The generic path (:meth:`CameraModel.project` around :func:`~egogeom.cameras.kannala_brandt.
kb_project`) is a chain of about thirty elementwise passes, several over strided views of the
``(N, 3)`` points (torch's strided ``atan2`` alone is six times its contiguous cost), and autograd
records every one of them. Here the coordinates are split into contiguous planes once, the
forward runs about twenty contiguous passes, and the backward is the Jacobian written out
(ten passes), so a forward + backward records one node instead of thirty.

With :math:`\rho = |(x, y)|`, :math:`\theta = \operatorname{atan2}(\rho, z)`,
:math:`d(\theta) = \theta (1 + k_1\theta^2 + \dots + k_4\theta^8)` and :math:`g = d / \rho`,
the normalised point is :math:`m = g\,(x, y)`, and

.. math::
    \frac{\partial m}{\partial (x, y)} = g I + D \frac{(x, y)(x, y)^\top}{\rho^2},\quad
    D = \frac{d'(\theta) z}{\rho^2 + z^2} - g,\qquad
    \frac{\partial m}{\partial z} = -\frac{d'(\theta)}{\rho^2 + z^2} (x, y),

:math:`\partial m / \partial k_i = \theta^{2i+1} (x, y) / \rho`. Every term is bounded on the
optical axis (``D`` is multiplied by direction cosines, never divided by :math:`\rho`), so the
gradient is exact there too. Points are scaled by their largest coordinate first (the map is
scale-free) so that no square overflows, and non-finite points are invalid with a zero gradient,
as in the generic path; the results equal it to rounding. With
:func:`~egogeom.cameras.compiled.compiled_kernels` the forward is one compiled, branch-free loop
(every point scaled) and the backward the same closed form.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from egogeom.cameras.compiled import compiled_kernels_enabled, kernel

__all__ = ["kb_project_fused"]


def _horner(t2: Tensor, coefs: tuple[Tensor, ...]) -> Tensor:
    """``1 + c0 t2 + c1 t2^2 + ...`` for per-camera coefficients ``(*batch, 1)``."""
    out = torch.addcmul(coefs[-2], t2, coefs[-1])
    for c in reversed(coefs[:-2]):
        out = torch.addcmul(c, t2, out)
    return out.mul_(t2).add_(1.0)


class _KBProject(torch.autograd.Function):
    @staticmethod
    def forward(
        ctx: Any, points: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor,
        skew: Tensor, k: Tensor, theta_max: Tensor,
    ) -> tuple[Tensor, Tensor]:  # fmt: skip
        ctx.inputs = (points, fx, fy, cx, cy, skew, k, theta_max)  # for higher-order gradients
        ctx.shapes = tuple(t.shape for t in (fx, fy, cx, cy, skew, k))
        x, y, z = (c.contiguous() for c in points.unbind(-1))  # planes (..., N)
        if compiled_kernels_enabled():  # one loop; the backward's planes only when asked
            grad = any(ctx.needs_input_grad[:7])
            uv, valid, saved = _project_planes(x, y, z, fx, fy, cx, cy, skew, k, theta_max, grad)
            if grad:
                ctx.save_for_backward(*saved, fx, fy, skew, k)
            ctx.mark_non_differentiable(valid)
            return uv, valid
        info = torch.finfo(points.dtype)
        r2 = torch.addcmul(x * x, y, y)
        n2 = torch.addcmul(r2, z, z)
        # Squares are safe between these bounds; outside them (or non-finite) the points are
        # scaled by their largest coordinate first (the map is scale-free), as the generic path.
        lo, hi = torch.aminmax(n2) if n2.numel() else (n2.new_ones(()), n2.new_ones(()))
        safe = bool((lo > info.tiny / info.eps) & (hi < info.max * info.eps))  # False for NaN
        inv = None
        if not safe:
            x, y, z, inv = _scaled(x, y, z)
            r2 = torch.addcmul(x * x, y, y)
        rho2 = torch.addcmul(r2, z, z, value=info.eps * info.eps).clamp_min_(info.tiny)
        rho = torch.sqrt(rho2)  # smooth through the axis, as the generic kernel
        theta = torch.atan2(rho, z)
        t2 = theta * theta
        kk = tuple(k[..., None, i] for i in range(4))
        valid = (theta <= theta_max[..., None]) & (torch.maximum(r2, z) > info.tiny)
        if inv is not None:
            valid &= inv > 0
        validf = valid.to(points.dtype)
        s_ = (theta / rho) * validf  # theta / rho, 0 where invalid
        q = torch.addcmul(kk[2], t2, kk[3])
        q = torch.addcmul(kk[1], t2, q)
        g = torch.addcmul(s_, s_ * t2, torch.addcmul(kk[0], t2, q))  # d / rho (broadcasts)
        mx, my = x * g, y * g
        u = torch.addcmul(mx * fx[..., None], validf, cx[..., None]).addcmul_(my, skew[..., None])
        v = torch.addcmul(my * fy[..., None], validf, cy[..., None])
        ctx.save_for_backward(x, y, z, inv, rho2, theta, g, validf, fx, fy, skew, k)
        ctx.mark_non_differentiable(valid)
        return torch.stack([u, v], -1), valid

    @staticmethod
    def backward(ctx: Any, grad_uv: Tensor, _grad_valid: Any) -> tuple[Tensor | None, ...]:
        if torch.is_grad_enabled():  # create_graph: differentiate the elementwise chain instead
            return _generic_backward(ctx.inputs, ctx.needs_input_grad, grad_uv)
        x, y, z, inv, rho2, theta, g, validf, fx, fy, skew, k = ctx.saved_tensors
        gu, gv = (c * validf for c in grad_uv.unbind(-1))
        need = ctx.needs_input_grad
        gmx = gu * fx[..., None]  # the gradient reaching the normalised point m
        gmy = torch.addcmul(gv * fy[..., None], gu, skew[..., None])
        a = torch.addcmul(gmx * x, gmy, y)  # (gmx, gmy) . (x, y)
        t2 = theta * theta
        kk = tuple(k[..., None, i] for i in range(4))
        grads: list[Tensor | None] = [None] * 8
        if need[0]:
            dprime = _horner(t2, tuple((2 * i + 3) * c for i, c in enumerate(kk)))
            n2 = torch.addcmul(rho2, z, z)
            coef = torch.addcdiv(-g, dprime * z, n2) * a / rho2  # D (x, y) . gm / rho^2
            gx = torch.addcmul(gmx * g, coef, x)
            gy = torch.addcmul(gmy * g, coef, y)
            gz = -a * dprime / n2
            gp = torch.stack([gx, gy, gz], -1)
            if inv is not None:  # the points were scaled by inv (a constant per point)
                gp = gp * inv[..., None]
            grads[0] = gp.sum_to_size(ctx.inputs[0].shape)  # a camera batch broadcast
        terms = {
            1: lambda: gu * (x * g),  # fx
            2: lambda: gv * (y * g),  # fy
            3: lambda: gu,  # cx
            4: lambda: gv,  # cy
            5: lambda: gu * (y * g),  # skew
        }
        for i, term in terms.items():
            if need[i]:
                grads[i] = term().sum(-1).sum_to_size(ctx.shapes[i - 1])
        if need[6]:  # d m / d k_j = theta^(2j + 3) (x, y) / rho
            p = a * theta / torch.sqrt(rho2)
            cols = []
            for _ in range(4):
                p = p * t2
                cols.append(p.sum(-1))
            grads[6] = torch.stack(cols, -1).sum_to_size(ctx.shapes[5])
        return tuple(grads)


@kernel
def _project_planes(
    x: Tensor, y: Tensor, z: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor,
    skew: Tensor, k: Tensor, theta_max: Tensor, save: bool,
) -> tuple[Tensor, Tensor, tuple[Tensor, ...]]:  # fmt: skip
    """The forward as one branch-free formula over coordinate planes ``(..., N)``, for
    compilation (every point is scaled). With ``save``, also the planes that the closed-form
    backward reads (the scaled coordinates, their scale, rho^2, theta, g, valid as 0/1)."""
    info = torch.finfo(x.dtype)
    x, y, z, inv = _scaled(x, y, z)
    r2 = x * x + y * y
    rho2 = torch.clamp_min(r2 + z * z * (info.eps * info.eps), info.tiny)
    theta = torch.atan2(torch.sqrt(rho2), z)
    t2 = theta * theta
    k1, k2, k3, k4 = (k[..., None, i] for i in range(4))
    valid = (theta <= theta_max[..., None]) & (torch.maximum(r2, z) > info.tiny) & (inv > 0)
    poly = 1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
    g = torch.where(valid, theta / torch.sqrt(rho2) * poly, 0.0)  # d / rho
    mx, my = x * g, y * g
    u = torch.where(valid, fx[..., None] * mx + skew[..., None] * my + cx[..., None], 0.0)
    v = torch.where(valid, fy[..., None] * my + cy[..., None], 0.0)
    saved = (x, y, z, inv, rho2, theta, g, valid.to(x.dtype)) if save else ()
    return torch.stack([u, v], -1), valid, saved


def _scaled(x: Tensor, y: Tensor, z: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The coordinates divided by each point's largest one, and that factor's inverse (0 for a
    non-finite point, which becomes the centre: invalid)."""
    big = torch.maximum(torch.maximum(x.abs(), y.abs()), z.abs())
    ok = torch.isfinite(big) & (big > 0)
    inv = torch.where(ok, torch.where(ok, big, 1.0).reciprocal(), 0.0)
    x, y, z = (torch.where(ok, c * inv, 0.0) for c in (x, y, z))
    return x, y, z, inv


def _generic_backward(
    inputs: tuple[Tensor, ...], need: tuple[bool, ...], grad_uv: Tensor
) -> tuple[Tensor | None, ...]:
    """The same gradient through the generic elementwise kernel, recorded for a further
    derivative (Hessians, or ``fit``'s Jacobian columns by double backward)."""
    from egogeom.cameras.kannala_brandt import kb_project

    points, *params = inputs
    scale = points.detach().abs().amax(-1, keepdim=True)
    finite = torch.isfinite(scale)
    scale = torch.where(finite & (scale > 0), scale, 1.0)
    uv, _ = kb_project(torch.where(finite, points / scale, 0.0), *params)
    wanted = [t for t, n in zip(inputs, need, strict=True) if n]
    found = iter(torch.autograd.grad(uv, wanted, grad_uv, create_graph=True, allow_unused=True))
    return tuple(next(found) if n else None for n in need)


def kb_project_fused(
    points: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor,
    skew: Tensor, k: Tensor, theta_max: Tensor,
) -> tuple[Tensor, Tensor]:  # fmt: skip
    """Kannala-Brandt projection of raw points (any scale, non-finite allowed), one autograd
    node. Shapes as :func:`~egogeom.cameras.kannala_brandt.kb_project`; returns uv (zeros where
    invalid) and valid."""
    return _KBProject.apply(points, fx, fy, cx, cy, skew, k, theta_max)
