r"""Least-squares conversion of one camera model into another (e.g. an OCamCalib calibration to KB).

:func:`fit` samples a grid of pixels over the source's valid image region, takes the source's unit
rays :math:`r_i` of those pixels :math:`p_i`, and minimises over the target's parameters

.. math::
    \sum_i \lVert \pi_t(r_i) - p_i \rVert^2 + f_0^2 \lVert \pi_t^{-1}(p_i) - r_i \rVert^2,

the reprojection error of the target's ``project`` and the (chordal ~ angular) error of its
``unproject``, scaled to pixels by the source's focal length :math:`f_0` at the centre. Both terms
are used so that every parameter is constrained, including models whose two directions have
separate parameters (OCam's two polynomials). Samples the target calls invalid cost a constant
penalty, so the optimiser cannot improve the fit by shrinking the target's domain.

The optimiser is ``scipy.optimize.least_squares`` (trust-region reflective, with bounds such as
alpha in [0, 1]). Its Jacobian comes from torch autograd through the target's own kernels, one
column per parameter by double backward (:math:`\partial (J^\top v)_k / \partial v = J_{:,k}`),
so it works for any :class:`~egogeom.cameras.base.CameraModel`, iterative inverses included, at
the cost of one backward pass per parameter.

Initial guesses come from the source: the principal point is the projection of the optical axis,
the focal lengths the image scale there, alpha (UCM/EUCM/DS) a closed-form fit of the UCM radius
law, KB starts equidistant and OCam from linear polynomial fits. A target class may provide its own
``_initial_guess(source, uv, rays) -> dict``; keyword arguments of :func:`fit` override any guess.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
import torch
from torch import Tensor

from egogeom.cameras.base import CameraModel

__all__ = ["fit", "fit_samples", "sample_rays"]

C = TypeVar("C", bound=CameraModel)
F64 = torch.float64

# Parameters held at their initial value unless ``fixed`` says otherwise.
_DEFAULT_FIXED: dict[str, tuple[str, ...]] = {
    "kannala_brandt": ("skew", "theta_limit"),
    "ocam": ("radius",),
}
_TINY = 1e-9
# Samples closer than this (rad) to the source's theta_max are not used.
_EDGE_MARGIN = math.radians(1.0)


# ---------------------------------------------------------------------------------- public API
def fit(
    source: CameraModel,
    target_model: type[C],
    *,
    n: int = 2000,
    max_theta: float | None = None,
    fixed: Sequence[str] | None = None,
    max_iter: int = 100,
    **init: Any,
) -> tuple[C, float]:
    """Fits ``target_model``'s parameters to ``source``'s rays by least squares.

    Args:
        source: a single (unbatched) camera of any model.
        target_model: the camera class to fit, e.g. ``KannalaBrandt``.
        n: about how many pixels to sample (a regular grid over the image, kept where the source
            is valid and, if given, the ray angle is at most ``max_theta``).
        max_theta: largest angle from the optical axis (rad) to fit, e.g. pi/2 for a pinhole.
        fixed: parameter names held at their initial value (default: KB's ``skew`` (0) and
            ``theta_limit`` (the source's theta_max), OCam's ``radius``; nothing for the others).
        max_iter: budget of residual evaluations of the optimiser.
        **init: initial values (or, with ``fixed``, fixed values) of target parameters.

    Returns:
        The fitted camera (the source's image size, dtype and device) and the largest angle (rad)
        between the fitted camera's ``unproject`` and the source's rays over the samples (pi for a
        sample the fitted camera cannot unproject).
    """
    if not isinstance(source, CameraModel):
        raise TypeError(f"fit: source must be a CameraModel, got {type(source).__name__}")
    if len(source.batch_shape) != 0:
        raise ValueError(
            f"fit: source must be a single camera, got batch_shape {tuple(source.batch_shape)}"
        )
    if not isinstance(n, int) or n < 16:
        raise ValueError(f"fit: n must be an integer >= 16, got {n!r}")
    if max_theta is not None and not (isinstance(max_theta, (int, float)) and max_theta > 0):
        raise ValueError(f"fit: max_theta must be a positive angle in radians, got {max_theta!r}")
    src = source.to(dtype=F64, device="cpu")  # the fit runs on the CPU in float64
    uv, rays = sample_rays(src, n=n, max_theta=max_theta)
    # project is fitted to the source's project, unproject to its unproject: they differ for
    # models whose two directions are separate fits (OCam).
    uv_project, _ = src.project(rays)
    cam, residual = fit_samples(
        uv, rays, target_model, source=src, width=source.width, height=source.height,
        fixed=fixed, max_iter=max_iter, uv_project=uv_project, **init,
    )  # fmt: skip
    return cam.to(dtype=source.dtype, device=source.device), residual


def sample_rays(
    source: CameraModel, n: int = 2000, max_theta: float | None = None
) -> tuple[Tensor, Tensor]:
    """``(M, 2)`` pixels on a grid over ``source``'s valid image region and their ``(M, 3)`` unit
    rays (float64), M ~ n. A sample is kept where the source unprojects it and projects its ray
    back, and the ray is at most ``max_theta`` (and 1 degree less than the source's theta_max)
    off-axis.

    A coarse pass finds the bounding box of the valid region, the grid of ~n pixels covers it.
    """
    src = source.to(F64)
    # Stay clear of the source's fold: a target fitted exactly would have its own domain boundary
    # there, and samples on it make the optimiser's path a wall of invalid points.
    limit = float(src.theta_max) - _EDGE_MARGIN
    if max_theta is not None:
        limit = min(limit, float(max_theta))

    def grid(
        u0: float, u1: float, v0: float, v1: float, side: int
    ) -> tuple[Tensor, Tensor, Tensor]:
        u = torch.linspace(u0, u1, side, dtype=F64, device=src.device)
        v = torch.linspace(v0, v1, side, dtype=F64, device=src.device)
        vv, uu = torch.meshgrid(v, u, indexing="ij")
        uv = torch.stack([uu.reshape(-1), vv.reshape(-1)], -1)
        rays, ok = src.unproject(uv)
        _, ok_back = src.project(rays)
        return uv, rays, ok & ok_back & (_angle_from_axis(rays) <= limit)

    w, h = src.width - 1.0, src.height - 1.0
    coarse = 65
    uv, _, keep = grid(0.0, w, 0.0, h, coarse)
    if bool(keep.any()):
        lo, hi = uv[keep].amin(0).tolist(), uv[keep].amax(0).tolist()
        pu, pv = w / (coarse - 1), h / (coarse - 1)
        lo = [max(lo[0] - pu, 0.0), max(lo[1] - pv, 0.0)]
        hi = [min(hi[0] + pu, w), min(hi[1] + pv, h)]
        uv, rays, keep = grid(lo[0], hi[0], lo[1], hi[1], max(4, math.ceil(math.sqrt(n))))
    if int(keep.sum()) < 10:
        raise ValueError(
            f"fit: only {int(keep.sum())} valid samples in the source's image region; "
            "increase n or max_theta"
        )
    return uv[keep], rays[keep]


def fit_samples(
    uv: Tensor,
    rays: Tensor,
    target_model: type[C],
    *,
    source: CameraModel,
    width: int,
    height: int,
    fixed: Sequence[str] | None = None,
    max_iter: int = 100,
    uv_project: Tensor | None = None,
    **init: Any,
) -> tuple[C, float]:
    """:func:`fit` on given correspondences ``uv (M, 2)`` <-> unit ``rays (M, 3)``.

    The target's ``unproject(uv)`` is fitted to ``rays`` and its ``project(rays)`` to
    ``uv_project`` (default ``uv``). ``source`` provides the initial guess (centre, focal length);
    the fit is done in float64.
    """
    if not (isinstance(target_model, type) and issubclass(target_model, CameraModel)):
        raise TypeError(f"fit: target_model must be a CameraModel subclass, got {target_model!r}")
    uv, rays = uv.detach().to(F64).cpu(), rays.detach().to(F64).cpu()
    uv_p = uv if uv_project is None else uv_project.detach().to(F64).cpu()
    names = target_model.param_names()
    unknown = sorted(set(init) - set(names))
    if unknown:
        raise ValueError(
            f"fit: unknown parameters {unknown} for {target_model.__name__}; known: {list(names)}"
        )
    fixed = tuple(_DEFAULT_FIXED.get(target_model.model, ()) if fixed is None else fixed)
    bad = sorted(set(fixed) - set(names))
    if bad:
        raise ValueError(
            f"fit: fixed names {bad} are not parameters of {target_model.__name__}: {list(names)}"
        )

    src = source.to(dtype=F64, device="cpu")
    cx, cy, fx, fy = _centre_and_focal(src)
    guess = _guess(target_model, src, uv, rays, cx, cy, fx, fy)
    guess.update({k: torch.as_tensor(v, dtype=F64) for k, v in init.items()})
    _fill_defaults(target_model, guess)
    free = [n for n in names if n not in fixed]
    if not free:
        raise ValueError("fit: every parameter is fixed; nothing to fit")
    shapes = {n: guess[n].shape for n in names}
    sizes = {n: int(np.prod(shapes[n])) for n in free}
    lo, hi = zip(*(_bounds(target_model.model, n, guess[n]) for n in free), strict=True)
    lb, ub = np.concatenate(lo), np.concatenate(hi)
    x0 = np.clip(np.concatenate([guess[n].reshape(-1).numpy() for n in free]), lb, ub)

    m = uv.shape[0]
    f0 = 0.5 * (fx + fy)
    penalty = float(max(width, height))

    def unflatten(x: np.ndarray) -> dict[str, Tensor]:
        out, i = dict(guess), 0
        for n in free:
            out[n] = torch.as_tensor(x[i : i + sizes[n]], dtype=F64).reshape(shapes[n])
            i += sizes[n]
        return out

    def residuals(params: dict[str, Tensor]) -> Tensor:
        cam = target_model(**params, width=width, height=height)  # type: ignore[call-arg]
        uv_t, ok_p = cam.project(rays)
        rays_t, ok_u = cam.unproject(uv)
        res_p = torch.where(ok_p[..., None], uv_t - uv_p, torch.full_like(uv_t, penalty))
        res_u = torch.where(ok_u[..., None], (rays_t - rays) * f0, torch.full_like(rays_t, penalty))
        return torch.cat([res_p, res_u], -1).reshape(-1)  # (5 M,)

    def fun(x: np.ndarray) -> np.ndarray:
        try:
            with torch.no_grad():
                return residuals(unflatten(x)).numpy()
        except ValueError:  # parameters the target rejects (outside its domain): a flat, high cost
            return np.full(5 * m, penalty)

    def jac(x: np.ndarray) -> np.ndarray:
        params = unflatten(x)
        leaves = {n: params[n].clone().requires_grad_(True) for n in free}
        try:
            res = residuals({**params, **leaves})
        except ValueError:
            return np.zeros((5 * m, len(x)))
        # Columns of J by double backward: g(v) = J^T v is linear in v, so dg_k/dv = J[:, k].
        # One backward per parameter, on a single camera (no per-sample batch of cameras).
        v = torch.zeros_like(res, requires_grad=True)
        grads = torch.autograd.grad(
            res, list(leaves.values()), grad_outputs=v, create_graph=True, allow_unused=True
        )
        cols = []
        for n, g in zip(free, grads, strict=True):
            for k in range(sizes[n]):
                gk = None if g is None or not g.requires_grad else g.reshape(-1)[k]
                col = (
                    None
                    if gk is None
                    else torch.autograd.grad(gk, v, retain_graph=True, allow_unused=True)[0]
                )
                cols.append(torch.zeros_like(res) if col is None else col)
        return torch.stack(cols, -1).detach().numpy()

    from scipy.optimize import least_squares  # here: scipy.optimize takes ~2 s to import

    sol = least_squares(
        fun,
        x0,
        jac=jac,
        bounds=(lb, ub),
        x_scale="jac",
        method="trf",
        max_nfev=max_iter,
        ftol=1e-12,
        xtol=1e-12,
        gtol=1e-12,
    )
    best = unflatten(sol.x)
    cam = target_model(**best, width=width, height=height)  # type: ignore[call-arg]
    with torch.no_grad():
        back, ok = cam.unproject(uv)
        err = torch.where(ok, _angle(back, rays), torch.full_like(ok, math.pi, dtype=F64))
    return cam, float(err.max())


# ---------------------------------------------------------------------------------- guesses
def _angle(a: Tensor, b: Tensor) -> Tensor:
    return torch.atan2(torch.linalg.cross(a, b).norm(dim=-1), (a * b).sum(-1))


def _angle_from_axis(rays: Tensor) -> Tensor:
    return torch.atan2(rays[..., :2].norm(dim=-1), rays[..., 2])


def _centre_and_focal(src: CameraModel) -> tuple[float, float, float, float]:
    """Principal point (projection of the optical axis) and image scale (px/rad) around it."""
    delta = 1e-4
    s, c = math.sin(delta), math.cos(delta)
    pts = torch.tensor([[0, 0, 1.0], [s, 0, c], [-s, 0, c], [0, s, c], [0, -s, c]], dtype=F64)
    uv, ok = src.project(pts)
    if not bool(ok.all()):
        raise ValueError("fit: the source camera does not project its optical axis validly")
    fx = float(uv[1, 0] - uv[2, 0]) / (2 * delta)
    fy = float(uv[3, 1] - uv[4, 1]) / (2 * delta)
    if not (fx > 0 and fy > 0):
        raise ValueError("fit: the source's image scale at the centre is not positive")
    return float(uv[0, 0]), float(uv[0, 1]), fx, fy


def _ucm_alpha(uv: Tensor, rays: Tensor, cx: float, cy: float, fx: float, fy: float) -> float:
    """Closed-form least-squares alpha of r = sin t / (alpha + (1 - alpha) cos t), kept feasible."""
    theta = _angle_from_axis(rays)
    m = torch.stack([(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy], -1).norm(dim=-1)
    use = theta > 0.2
    alpha = 0.5
    if bool(use.any()):
        a = 1 - torch.cos(theta[use])
        b = torch.sin(theta[use]) / m[use] - torch.cos(theta[use])
        alpha = float((a * b).sum() / (a * a).sum())
    # every sample must stay inside theta_max = acos(-w(alpha)): w(alpha) > -cos(theta_s)
    c0 = max(0.0, -math.cos(float(theta.max())))
    lo, hi = c0 / (1 + c0) + 0.02, 1 / (1 + c0) - 0.02
    return min(max(alpha, lo), hi) if lo < hi else 0.5


def _ds_xi_alpha(
    uv: Tensor, rays: Tensor, cx: float, cy: float, fx: float, fy: float
) -> tuple[float, float]:
    """Double Sphere (xi, alpha) by a grid over xi with alpha in closed form for each.

    On the unit sphere m = sin t / (alpha d2 + (1 - alpha) zs) with zs = xi + cos t,
    d2 = sqrt(1 + 2 xi cos t + xi^2), and fx = f (1 + xi): linear in alpha for fixed xi. The
    radius law has a long, curved valley in (f, xi, alpha); starting in the right part of it
    matters more than any optimiser setting.
    """
    theta = _angle_from_axis(rays).numpy()
    m0 = torch.stack([(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy], -1).norm(dim=-1).numpy()
    use = theta > 0.05
    if not use.any():
        return 0.0, 0.5
    th, m0 = theta[use], m0[use]
    best = (math.inf, 0.0, 0.5)
    for xi in np.linspace(-0.6, 0.98, 80):
        m = m0 / (1 + xi)  # normalised by the DS focal length f (1 + xi)
        zs = xi + np.cos(th)
        d2 = np.sqrt(1 + 2 * xi * np.cos(th) + xi * xi)
        a, b = d2 - zs, np.sin(th) / m - zs
        alpha = float(np.clip((a * b).sum() / max((a * a).sum(), 1e-300), 0.0, 1.0))
        w1 = min(alpha, 1 - alpha) / max(alpha, 1 - alpha)
        w2 = xi * (1 - w1 * w1) + w1 * math.sqrt(max(0.0, 1 - xi * xi * (1 - w1 * w1)))
        if math.acos(max(-1.0, min(1.0, -w2))) <= th.max() + 1e-3:
            continue  # some sample outside this camera's domain
        pred = np.sin(th) / (alpha * d2 + (1 - alpha) * zs)
        err = float(((pred - m) ** 2).sum())
        if err < best[0]:
            best = (err, float(xi), alpha)
    return best[1], best[2]


def _guess(
    model: type[CameraModel],
    src: CameraModel,
    uv: Tensor,
    rays: Tensor,
    cx: float,
    cy: float,
    fx: float,
    fy: float,
) -> dict[str, Tensor]:
    hook: Callable[..., dict[str, Any]] | None = getattr(model, "_initial_guess", None)
    if hook is not None:
        return {k: torch.as_tensor(v, dtype=F64) for k, v in hook(src, uv, rays).items()}
    t = lambda x: torch.tensor(x, dtype=F64)  # noqa: E731
    name = model.model
    base = {"fx": t(fx), "fy": t(fy), "cx": t(cx), "cy": t(cy)}
    if name == "pinhole":
        return base
    if name == "ucm":
        return {**base, "alpha": t(_ucm_alpha(uv, rays, cx, cy, fx, fy))}
    if name == "eucm":
        return {**base, "alpha": t(_ucm_alpha(uv, rays, cx, cy, fx, fy)), "beta": t(1.0)}
    if name == "double_sphere":
        xi, alpha = _ds_xi_alpha(uv, rays, cx, cy, fx, fy)
        # near the centre u ~ fx theta / (1 + xi)
        return {
            **base,
            "fx": t(fx * (1 + xi)),
            "fy": t(fy * (1 + xi)),
            "xi": t(xi),
            "alpha": t(alpha),
        }
    if name == "kannala_brandt":  # equidistant start, valid as far as the source was sampled
        theta_limit = min(math.pi, float(src.theta_max))
        return {
            **base,
            "k": torch.zeros(4, dtype=F64),
            "skew": t(0.0),
            "theta_limit": t(theta_limit),
        }
    if name == "ocam":  # polynomial lengths of an OCam source, else OCamCalib-like defaults
        lengths = {}
        if src.model == "ocam":
            lengths = {"n_c2w": src.poly_c2w.shape[-1], "n_w2c": src.poly_w2c.shape[-1]}  # type: ignore[attr-defined]
        return _ocam_guess(uv, rays, cx, cy, **lengths)
    raise ValueError(
        f"fit: no initial guess for model {name!r}; pass every parameter as a keyword or give "
        f"{model.__name__} a classmethod _initial_guess(source, uv, rays)"
    )


def _ocam_guess(
    uv: Tensor, rays: Tensor, cx: float, cy: float, n_c2w: int = 6, n_w2c: int = 13
) -> dict[str, Tensor]:
    """OCam with identity affine and both polynomials fitted linearly to the samples."""
    q = uv - torch.tensor([cx, cy], dtype=F64)
    rho = q.norm(dim=-1).numpy()
    phi = _angle_from_axis(rays).numpy()
    radius = float(rho.max()) * 1.0001
    # W2C: rho as a polynomial of the elevation phi - pi/2 (ascending powers)
    w2c = np.linalg.lstsq(
        np.stack([(phi - math.pi / 2) ** i for i in range(n_w2c)], 1), rho, rcond=None
    )[0]
    # C2W: the ray (q, -C2W(rho)) has angle phi, so C2W(rho) = -rho / tan(phi); fit in rho / radius
    use = rho > 1e-3 * radius
    s = rho[use] / radius
    r = rays.numpy()[use]
    z = -rho[use] * r[:, 2] / np.maximum(np.linalg.norm(r[:, :2], axis=1), 1e-300)
    c2w = np.linalg.lstsq(np.stack([s**i for i in range(n_c2w)], 1), z, rcond=None)[
        0
    ] / radius ** np.arange(n_c2w)
    t = lambda x: torch.tensor(x, dtype=F64)  # noqa: E731
    return {
        "xc": t(cx), "yc": t(cy), "c": t(1.0), "d": t(0.0), "e": t(0.0),
        "poly_c2w": torch.as_tensor(c2w, dtype=F64), "poly_w2c": torch.as_tensor(w2c, dtype=F64),
        "radius": t(radius),
    }  # fmt: skip


def _fill_defaults(model: type[CameraModel], guess: dict[str, Tensor]) -> None:
    """Parameters the guess leaves out take their dataclass default (e.g. KB's theta_limit)."""
    for f in dataclasses.fields(model):  # type: ignore[arg-type]
        if f.name in model.meta_fields or f.name in guess:
            continue
        if f.default is dataclasses.MISSING:
            raise ValueError(
                f"fit: no initial value for {model.__name__}.{f.name}; pass {f.name}=..."
            )
        guess[f.name] = torch.as_tensor(f.default, dtype=F64)


def _bounds(model: str, name: str, value: Tensor) -> tuple[np.ndarray, np.ndarray]:
    size = max(1, int(value.numel()))
    lo, hi = np.full(size, -np.inf), np.full(size, np.inf)
    if name in ("fx", "fy", "beta") or (model == "ocam" and name == "c"):
        lo[:] = _TINY
    elif name == "alpha":
        lo[:], hi[:] = 0.0, 1.0
    elif name == "xi":
        lo[:], hi[:] = -1.0, 1.0
    elif model == "ocam" and name == "poly_c2w":
        hi[0] = -_TINY
    return lo, hi
