"""Double Sphere, UCM and EUCM: closed forms, validity domains, gradients, interface."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import brentq

from egogeom.cameras import EUCM, UCM, DoubleSphere, Pinhole, camera_from_dict

F64 = torch.float64
W, H = 640, 480

unit = st.floats(0.0, 1.0)


def make(model, fx=300.0, fy=310.0, cx=320.5, cy=239.0, alpha=0.6, beta=1.2, xi=0.3, dtype=F64):
    kw = dict(fx=torch.tensor(fx, dtype=dtype), fy=fy, cx=cx, cy=cy, alpha=alpha, width=W, height=H)
    if model is EUCM:
        kw["beta"] = beta
    if model is DoubleSphere:
        kw["xi"] = xi
    return model(**kw)


@st.composite
def cameras(draw, model):
    """Random cameras of ``model`` over its whole parameter range (boundaries included)."""
    alpha = draw(st.one_of(st.sampled_from([0.0, 0.5, 1.0]), st.floats(0.0, 1.0)))
    beta = draw(st.floats(0.3, 3.0))
    xi = draw(st.one_of(st.sampled_from([-0.5, 0.0, 1.0]), st.floats(-0.5, 1.0)))
    fx = draw(st.floats(100.0, 600.0))
    fy = fx * draw(st.floats(0.9, 1.1))
    return make(
        model,
        fx=fx,
        fy=fy,
        cx=draw(st.floats(250, 350)),
        cy=draw(st.floats(200, 280)),
        alpha=alpha,
        beta=beta,
        xi=xi,
    )


def rays_at(theta, phi):
    return torch.stack(
        [torch.sin(theta) * torch.cos(phi), torch.sin(theta) * torch.sin(phi), torch.cos(theta)], -1
    )


def angle(a, b):
    return torch.atan2(torch.linalg.cross(a, b).norm(dim=-1), (a * b).sum(-1))


MODELS = [UCM, EUCM, DoubleSphere]


# ------------------------------------------------------------------ round trips and domains
@pytest.mark.parametrize("model", MODELS)
@given(data=st.data())
def test_project_then_unproject_is_exact_inside_the_domain(model, data):
    cam = data.draw(cameras(model))
    tmax = float(cam.theta_max)
    frac = torch.tensor(data.draw(st.lists(unit, min_size=1, max_size=8)), dtype=F64)
    theta = frac * min(tmax, math.pi) * (1 - 1e-6)
    phi = torch.tensor(
        data.draw(st.lists(st.floats(0, 2 * math.pi), min_size=len(frac), max_size=len(frac))),
        dtype=F64,
    )
    dist = torch.tensor(
        data.draw(st.lists(st.floats(1e-3, 1e3), min_size=len(frac), max_size=len(frac))), dtype=F64
    )
    rays = rays_at(theta, phi)
    uv, valid = cam.project(rays * dist[:, None])
    assert valid.all()
    back, ok = cam.unproject(uv)
    assert ok.all()
    # Near pi the image radius grows without bound and rounding of uv dominates.
    tol = 1e-9 if tmax < 3.0 else 1e-6
    assert angle(back, rays).max() < tol
    torch.testing.assert_close(back.norm(dim=-1), torch.ones_like(dist))


@pytest.mark.parametrize("model", MODELS)
@given(data=st.data())
def test_unproject_then_project_is_exact(model, data):
    cam = data.draw(cameras(model))
    uv = torch.tensor(
        data.draw(
            st.lists(st.tuples(st.floats(-200, 840), st.floats(-200, 680)), min_size=1, max_size=8)
        ),
        dtype=F64,
    )
    rays, ok = cam.unproject(uv)
    uv2, ok2 = cam.project(rays)
    assert (ok2[ok]).all()
    if ok.any():
        err = (uv2 - uv)[ok].norm(dim=-1).max()
        assert err < 1e-6
    assert torch.isfinite(rays).all() and torch.isfinite(uv2).all()


@pytest.mark.parametrize("model", MODELS)
@given(data=st.data())
def test_points_past_theta_max_are_invalid_and_finite(model, data):
    cam = data.draw(cameras(model))
    tmax = float(cam.theta_max)
    if tmax > math.pi - 1e-3:
        return
    frac = data.draw(st.floats(1e-3, 1.0))
    theta = torch.tensor([tmax + frac * (math.pi - tmax)], dtype=F64)
    uv, valid = cam.project(rays_at(theta, torch.tensor([0.7], dtype=F64)) * 2.0)
    assert not valid.any() and torch.isfinite(uv).all()


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("alpha", [0.0, 0.2, 0.5, 0.6, 0.8, 1.0])
@pytest.mark.parametrize("xi", [-0.5, 0.0, 0.4, 1.0])
def test_theta_max_is_the_fold_of_the_projection(model, alpha, xi):
    """theta_max is where the image radius stops increasing (the map is injective below it)."""
    if model is not DoubleSphere and xi != 0.0:
        return
    cam = make(model, alpha=alpha, xi=xi, beta=1.7)
    theta = torch.linspace(0, math.pi, 40001, dtype=F64)[1:-1]
    uv, valid = cam.project(rays_at(theta, torch.zeros_like(theta)))
    r = uv[:, 0] - cam.cx
    tmax = float(cam.theta_max)
    inside = theta < tmax
    away = (theta - tmax).abs() > 1e-9  # rounding decides the sample that lands on the boundary
    assert torch.equal(valid[away], inside[away])  # the mask is exactly theta < theta_max
    assert (r[inside][1:] > r[inside][:-1]).all()  # strictly increasing: injective
    # Past theta_max, evaluating the raw formula would fold back (radius decreasing) or flip sign.
    if tmax < math.pi - 1e-3:
        th = torch.tensor([tmax - 1e-4, tmax + 1e-4], dtype=F64)
        _, v = cam.project(rays_at(th, torch.zeros_like(th)))
        assert v.tolist() == [True, False]


def test_double_sphere_validity_is_exact_where_the_published_bound_is_not():
    """For xi < 0 the often-quoted w2 = (w1 + xi) / sqrt(2 w1 xi + xi^2 + 1) admits folded rays."""
    cam = make(DoubleSphere, alpha=1.0, xi=-0.3)
    w1, xi = 0.0, -0.3
    published = math.acos(-(w1 + xi) / math.sqrt(2 * w1 * xi + xi * xi + 1))
    exact = math.acos(0.3)  # alpha = 1: the shifted point must stay in front, cos(theta) > -xi
    assert float(cam.theta_max) == pytest.approx(exact, abs=1e-12)
    assert published > exact + 1e-3


# ------------------------------------------------------------------ independent references
@given(alpha=st.floats(0.0, 1.0), xi_free=st.booleans())
def test_ucm_matches_mei_form_and_special_cases(alpha, xi_free):
    cam = make(UCM, alpha=alpha)
    theta = torch.linspace(0, 0.999 * min(float(cam.theta_max), 3.1), 50, dtype=F64)
    p = rays_at(theta, torch.full_like(theta, 0.4)) * 3.0
    uv, _ = cam.project(p)
    if (
        alpha < 1
    ):  # Mei: gamma = f / (1 - alpha), xi = alpha / (1 - alpha), u = gamma x / (z + xi |p|) + c
        xi = alpha / (1 - alpha)
        d = p.norm(dim=-1)
        ref = torch.stack(
            [
                300 / (1 - alpha) * p[:, 0] / (p[:, 2] + xi * d) + 320.5,
                310 / (1 - alpha) * p[:, 1] / (p[:, 2] + xi * d) + 239,
            ],
            -1,
        )
        torch.testing.assert_close(uv, ref, rtol=1e-10, atol=1e-8)
    # EUCM with beta = 1 and DS with xi = 0 are the UCM.
    torch.testing.assert_close(make(EUCM, alpha=alpha, beta=1.0).project(p)[0], uv)
    torch.testing.assert_close(make(DoubleSphere, alpha=alpha, xi=0.0).project(p)[0], uv)


def test_ucm_special_cases_pinhole_and_stereographic():
    theta = torch.linspace(0, 1.4, 30, dtype=F64)
    p = rays_at(theta, torch.full_like(theta, 1.1))
    pin = Pinhole(fx=300.0, fy=310.0, cx=320.5, cy=239.0, width=W, height=H).to(F64)
    torch.testing.assert_close(make(UCM, alpha=0.0).project(p)[0], pin.project(p)[0])
    uv, _ = make(UCM, fx=300.0, fy=300.0, alpha=0.5).project(p)
    r = (uv - torch.tensor([320.5, 239.0], dtype=F64)).norm(dim=-1)
    torch.testing.assert_close(r, 2 * 300 * torch.tan(theta / 2))


@pytest.mark.parametrize("model", MODELS)
def test_unproject_matches_numerical_inversion(model):
    """Solve r(theta) = r_pixel with scipy's brentq on the forward model (not the inverse)."""
    cam = make(model, fx=300.0, fy=300.0, alpha=0.62, beta=1.3, xi=0.25)
    tmax = float(cam.theta_max)

    def radius(t):
        uv, _ = cam.project(rays_at(torch.tensor([t], dtype=F64), torch.zeros(1, dtype=F64)))
        return float(uv[0, 0] - cam.cx)

    for target in [1.0, 100.0, 400.0, 0.95 * radius(0.999 * tmax)]:
        t = brentq(lambda s, r=target: radius(s) - r, 0.0, 0.999 * tmax, xtol=1e-14)
        ray, ok = cam.unproject(torch.tensor([[float(cam.cx) + target, float(cam.cy)]], dtype=F64))
        assert ok.all()
        assert abs(float(torch.atan2(ray[0, 0], ray[0, 2])) - t) < 1e-10


# ------------------------------------------------------------------ gradients
def _cam_from(model, params):
    return model(**params, width=W, height=H)


def _params(model, alpha=0.6):
    p = {"fx": 300.0, "fy": 310.0, "cx": 320.5, "cy": 239.0, "alpha": alpha}
    if model is EUCM:
        p["beta"] = 1.2
    if model is DoubleSphere:
        p["xi"] = 0.3
    return {k: torch.tensor(v, dtype=F64, requires_grad=True) for k, v in p.items()}


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("alpha", [0.3, 0.7])
def test_gradcheck_project_unproject_depth(model, alpha):
    params = _params(model, alpha)
    names = list(params)
    pts = torch.tensor(
        [[0.2, -0.1, 1.0], [1.0, 0.5, -0.2], [1e-3, 0.0, 1.0]], dtype=F64, requires_grad=True
    )
    uv = torch.tensor(
        [[400.0, 200.0], [150.0, 420.0], [320.6, 239.0]], dtype=F64, requires_grad=True
    )
    depth = torch.tensor([1.0, 2.0, 0.5], dtype=F64, requires_grad=True)

    def proj(p, *vals):
        return _cam_from(model, dict(zip(names, vals, strict=True))).project(p)[0]

    def unproj(q, *vals):
        return _cam_from(model, dict(zip(names, vals, strict=True))).unproject(q)[0]

    def unproj_depth(q, dep, *vals):
        return _cam_from(model, dict(zip(names, vals, strict=True))).unproject_depth(q, dep)[0]

    vals = tuple(params.values())
    assert torch.autograd.gradcheck(proj, (pts, *vals))
    assert torch.autograd.gradcheck(unproj, (uv, *vals))
    assert torch.autograd.gradcheck(unproj_depth, (uv, depth, *vals))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("alpha", [0.0, 0.5, 0.8, 1.0])
def test_no_nan_in_values_or_gradients_at_singular_points(model, alpha):
    params = _params(model, alpha)
    cam = _cam_from(model, params)
    tmax = float(cam.theta_max.detach())
    # optical axis (r = 0), the origin, behind, and exactly on the validity boundary
    pts = torch.tensor(
        [
            [0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, -1.0],
            [math.sin(tmax), 0.0, math.cos(tmax)],
            [1.0, 0.0, 0.0],
        ],
        dtype=F64, requires_grad=True,
    )  # fmt: skip
    uv, valid = cam.project(pts)
    assert bool(valid[0]) and not bool(valid[1])
    torch.testing.assert_close(uv[0], torch.stack([cam.cx, cam.cy]).detach())
    # principal point, far outside, and (for alpha > 1/2) the rim r^2 = 1 / (2 alpha - 1)
    r_rim = 1 / math.sqrt(2 * alpha - 1) if alpha > 0.5 else 10.0
    pix = torch.tensor(
        [[320.5, 239.0], [5000.0, -4000.0], [320.5 + 300 * r_rim, 239.0]],
        dtype=F64,
        requires_grad=True,
    )
    rays, ok = cam.unproject(pix)
    assert bool(ok[0])
    torch.testing.assert_close(rays[0], torch.tensor([0.0, 0.0, 1.0], dtype=F64))
    loss = (
        cam.theta_max
        + uv.sum()
        + rays.sum()
        + cam.unproject_depth(pix, torch.ones(3, dtype=F64), kind="z")[0].sum()
    )
    grads = torch.autograd.grad(loss, [pts, pix, *params.values()], allow_unused=True)
    for g in grads:
        assert g is None or torch.isfinite(g).all()
    assert torch.isfinite(uv).all() and torch.isfinite(rays).all()


# ------------------------------------------------------------------ interface
@pytest.mark.parametrize("model", MODELS)
def test_batched_cameras_broadcast_against_points(model):
    cams = [
        make(model, fx=200.0 + 50 * i, alpha=0.3 + 0.2 * i, xi=0.1 * i, beta=0.8 + 0.3 * i)
        for i in range(3)
    ]
    batch = model.stack(cams)
    assert batch.batch_shape == (3,)
    torch.manual_seed(0)
    pts = torch.randn(3, 5, 3, dtype=F64)
    pts[..., 2] = pts[..., 2].abs() + 0.2
    uv, valid = batch.project(pts)
    rays, _ = batch.unproject(uv)
    for i, c in enumerate(cams):
        uvi, vi = c.project(pts[i])
        torch.testing.assert_close(uv[i], uvi)
        assert torch.equal(valid[i], vi)
        torch.testing.assert_close(rays[i], c.unproject(uvi)[0])
    # extra leading dims of the points broadcast too (2, 3, 5, 3) vs batch (3,)
    uv2, _ = batch.project(pts.expand(2, 3, 5, 3))
    torch.testing.assert_close(uv2[1], uv)


@pytest.mark.parametrize("model", MODELS)
def test_float32_matches_float64(model):
    cam = make(model)
    cam32 = cam.to(torch.float32)
    assert cam32.dtype == torch.float32
    theta = torch.linspace(0, 0.95 * float(cam.theta_max), 40, dtype=F64)
    p = rays_at(theta, torch.full_like(theta, 2.0)) * 1.5
    uv, _ = cam.project(p)
    uv32, ok32 = cam32.project(p.float())
    assert uv32.dtype == torch.float32 and ok32.all()
    torch.testing.assert_close(uv32.double(), uv, rtol=1e-5, atol=2e-3)
    rays32, _ = cam32.unproject(uv32)
    assert angle(rays32.double(), p / 1.5).max() < 1e-4


@pytest.mark.parametrize("model", MODELS)
def test_dict_round_trip_and_intrinsics_ops(model):
    cam = make(model)
    back = camera_from_dict(cam.to_dict())
    assert type(back) is model
    for n, t in cam.params().items():
        torch.testing.assert_close(getattr(back, n).to(F64), t)
    pts = torch.tensor([[0.3, -0.2, 1.0], [1.0, 0.4, 0.1]], dtype=F64)
    uv, _ = cam.project(pts)
    torch.testing.assert_close(cam.resized(320, 240).project(pts)[0], (uv + 0.5) * 0.5 - 0.5)
    torch.testing.assert_close(
        cam.cropped(10, 20, 300, 200).project(pts)[0], uv - torch.tensor([10.0, 20.0], dtype=F64)
    )
    torch.testing.assert_close(
        cam.normalized().project(pts)[0], uv / torch.tensor([W, H], dtype=F64)
    )
    assert cam.fov.item() == pytest.approx(2 * cam.theta_max.item())


@pytest.mark.parametrize(
    "model, bad, match",
    [
        (UCM, {"alpha": 1.2}, "alpha"),
        (UCM, {"alpha": -0.1}, "alpha"),
        (UCM, {"fx": -1.0}, "focal"),
        (EUCM, {"beta": 0.0}, "beta"),
        (DoubleSphere, {"xi": 1.5}, "xi"),
        (DoubleSphere, {"fy": 0.0}, "focal"),
    ],
)
def test_bad_params_are_named(model, bad, match):
    kw = {k: v.detach() for k, v in _params(model).items()}
    kw.update({k: torch.tensor(v, dtype=F64) for k, v in bad.items()})
    with pytest.raises(ValueError, match=match):
        model(**kw, width=W, height=H)
    with pytest.raises(ValueError, match="broadcast"):
        model(
            **{**kw, "fx": torch.ones(2, dtype=F64), "fy": torch.ones(3, dtype=F64)},
            width=W,
            height=H,
        )


def test_eucm_theta_max_formula_against_brute_force():
    for alpha, beta in [(0.3, 0.5), (0.7, 2.0), (0.55, 1.0), (0.9, 0.4)]:
        cam = make(EUCM, alpha=alpha, beta=beta)
        w = min(alpha, 1 - alpha) / max(alpha, 1 - alpha)
        # boundary on the unit sphere: cos(t) = -w sqrt(beta sin^2 t + cos^2 t), cos(t) < 0
        t = brentq(
            lambda s, w=w, b=beta: (
                math.cos(s) + w * math.sqrt(b * math.sin(s) ** 2 + math.cos(s) ** 2)
            ),
            math.pi / 2,
            math.pi,
        )
        assert float(cam.theta_max) == pytest.approx(t, abs=1e-10)
        assert np.isfinite(t)


@pytest.mark.parametrize("model", MODELS)
def test_kernels_trace_without_graph_breaks(model):
    """No host syncs or data-dependent Python control flow in the kernels (torch.compile)."""
    cam = make(model)
    pts = torch.tensor([[0.1, -0.2, 1.0], [0.0, 0.0, 0.0], [1.0, 0.0, -0.5]], dtype=F64)
    uv = torch.tensor([[320.5, 239.0], [100.0, 400.0], [9000.0, 0.0]], dtype=F64)
    proj = torch.compile(cam._project, backend="eager", fullgraph=True)
    unproj = torch.compile(cam._unproject, backend="eager", fullgraph=True)
    torch.testing.assert_close(proj(pts)[0], cam.project(pts)[0])
    torch.testing.assert_close(unproj(uv)[0], cam.unproject(uv)[0])
