"""The fused Kannala-Brandt projection equals the generic path (values and every gradient)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.cameras import CameraModel, KannalaBrandt
from egogeom.cameras.kb_fused import kb_project_fused

F64 = torch.float64


def camera(dtype=F64, batch=(), k=(0.021, -0.0046, 0.00071, -0.000052), skew=0.7):
    def t(v):
        x = torch.tensor(v, dtype=dtype)
        return x.expand(*batch, *x.shape).clone() if batch else x

    return KannalaBrandt(
        fx=t(190.0), fy=t(193.0), cx=t(319.5), cy=t(317.0), k=t(list(k)), skew=t(skew),
        width=640, height=640,
    )  # fmt: skip


def generic(cam, points):
    """The generic path: the base class's scaling and masks around the elementwise kernel."""
    return CameraModel.project(cam, points)


def points_at(n, max_deg, seed, dtype=F64):
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(0, max_deg, n))
    ph = rng.uniform(-np.pi, np.pi, n)
    d = 10.0 ** rng.uniform(-3, 3, n)
    p = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1) * d[:, None]
    return torch.from_numpy(p).to(dtype)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), dtype=st.sampled_from([torch.float32, F64]))
def test_values_equal_the_generic_path_past_90_degrees(seed, dtype):
    cam = camera(dtype)
    pts = points_at(400, 170.0, seed, dtype)
    (a, va), (b, vb) = cam.project(pts), generic(cam, pts)
    assert torch.equal(va, vb)
    # a few ulps of the pixel value (the two paths order their roundings differently)
    atol, rtol = (2e-4, 2e-6) if dtype == torch.float32 else (1e-9, 1e-12)
    torch.testing.assert_close(a, b, atol=atol, rtol=rtol)


def test_every_gradient_equals_the_generic_paths_autograd():
    names = ("fx", "fy", "cx", "cy", "skew", "k")
    base = camera(batch=(2,))
    pts = points_at(60, 150.0, 3).reshape(2, 30, 3)
    pts[0, 0] = torch.tensor([0.0, 0.0, 2.0])  # on the optical axis
    pts[1, 0] = torch.tensor([1e-160, -1e-160, 1e-160])  # tiny
    pts[1, 1] = torch.tensor([1e150, 2e150, -1e150])  # huge
    w = torch.randn(2, 30, 2, dtype=F64)
    grads = []
    for project in (KannalaBrandt.project, generic):
        p = pts.clone().requires_grad_()
        leaves = {n: getattr(base, n).clone().requires_grad_() for n in names}
        cam = base.replace(**leaves)
        uv, valid = project(cam, p)
        (uv * w).sum().backward()
        grads.append([p.grad, *(leaves[n].grad for n in names)])
    for a, b in zip(*grads, strict=True):
        assert torch.isfinite(a).all()
        torch.testing.assert_close(a, b, atol=1e-9, rtol=1e-9)


def test_gradcheck_in_float64_including_broadcast_batches():
    cam = camera(batch=(3,))
    pts = points_at(8, 120.0, 5)[None].expand(3, 8, 3).clone().requires_grad_()
    vals = [getattr(cam, n).clone().requires_grad_() for n in ("fx", "fy", "cx", "cy", "skew", "k")]

    def f(p, fx, fy, cx, cy, skew, k):
        return kb_project_fused(p, fx, fy, cx, cy, skew, k, cam.theta_max)[0]

    assert torch.autograd.gradcheck(f, (pts, *vals))
    # The double backward fit() uses. Its Jacobian spans 1e-3 to 1e5 (points 1e-3 to 1e3 m away):
    # the finite differences' rounding, which follows the reduction order of the worker's
    # threads, reached 1.3e-5 on a 2.8e-3 entry in one CI run, past the default atol of 1e-5.
    assert torch.autograd.gradgradcheck(f, (pts, *vals), atol=1e-4)
    shared = points_at(8, 120.0, 6).requires_grad_()  # one point set seen by three cameras
    assert torch.autograd.gradcheck(f, (shared, *vals))


def test_invalid_points_are_masked_with_zero_gradients():
    cam = camera(k=(-0.1, 0.0, 0.0, 0.0))  # d' = 1 - 0.3 theta^2: theta_max = 1.83 rad
    bad = [(math.nan, 0.0, 1.0), (math.inf, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, -1.0)]
    beyond = (math.sin(2.0), 0.0, math.cos(2.0))
    pts = torch.tensor([(0.1, 0.2, 1.0), *bad, beyond], dtype=F64, requires_grad=True)
    uv, valid = cam.project(pts)
    assert valid.tolist() == [True] + [False] * 5
    assert (uv[1:] == 0).all() and torch.isfinite(uv).all()
    uv.sum().backward()
    assert torch.isfinite(pts.grad).all() and (pts.grad[1:] == 0).all()
    with pytest.raises(ValueError, match="points"):
        cam.project(torch.zeros(4, 2, dtype=F64))


def test_torch_func_transforms_take_the_generic_path():
    cam = camera()
    pts = points_at(5, 100.0, 8)
    jac = torch.func.jacfwd(lambda p: cam.project(p)[0])(pts)  # (5, 2, 5, 3)
    p = pts.clone().requires_grad_()
    uv = cam.project(p)[0]
    rows = [torch.autograd.grad(uv[:, j].sum(), p, retain_graph=True)[0] for j in range(2)]
    for j in range(2):  # the points are independent: the Jacobian is block diagonal
        torch.testing.assert_close(jac[:, j].diagonal(dim1=0, dim2=1).T, rows[j])
    batched = torch.func.vmap(lambda q: cam.project(q)[0])(pts[None].expand(3, 5, 3))
    torch.testing.assert_close(batched[1], uv.detach())


def test_unproject_fast_path_equals_the_generic_path_and_falls_back_on_bad_pixels():
    cam = camera()
    uv = cam.project(points_at(300, 120.0, 11))[0]
    uv = torch.cat([uv, torch.tensor([[5000.0, 5000.0]], dtype=F64)])  # outside the circle
    (a, va), (b, vb) = cam.unproject(uv), CameraModel.unproject(cam, uv)
    assert torch.equal(a, b) and torch.equal(va, vb) and not bool(va[-1])
    bad = uv.clone()
    bad[3, 0] = math.nan  # one NaN pixel: the generic path masks it, the rest is unchanged
    rays, ok = cam.unproject(bad)
    assert not bool(ok[3]) and torch.equal(rays[3], torch.tensor([0.0, 0.0, 1.0], dtype=F64))
    keep = torch.arange(len(uv)) != 3
    assert torch.equal(rays[keep], a[keep])
