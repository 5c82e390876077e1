"""Fisheye624 (Aria; COLMAP RAD_TAN_THIN_PRISM_FISHEYE): pycolmap, KB reduction, round trips,
gradients, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.cameras import Fisheye624, KannalaBrandt
from tests.colmap_reference import assert_matches_pycolmap

F64 = torch.float64
K6 = [0.02, -0.004, 5e-4, -4e-5, 2e-6, -1e-7]
P = [1e-4, -2e-4]
S = [3e-4, -1e-5, -2e-4, 2e-5]


def cam(k=K6, p=P, s=S, dtype=F64, theta_limit=math.pi, batch=()):
    def t(v):
        x = torch.tensor(v, dtype=dtype)
        return x.expand(*batch, *x.shape) if batch else x

    return Fisheye624(
        fx=t(190.0), fy=t(191.0), cx=t(320.0), cy=t(240.0), k=t(k), p=t(p), s=t(s),
        width=640, height=480, theta_limit=theta_limit,
    )  # fmt: skip


def rays(max_deg, n=300, seed=0, min_deg=0.0):
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(min_deg, max_deg, n))
    ph = rng.uniform(-np.pi, np.pi, n)
    return torch.from_numpy(
        np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    )


def test_matches_pycolmap_rad_tan_thin_prism_fisheye():
    pycolmap = pytest.importorskip("pycolmap")
    ref = pycolmap.Camera(
        model="RAD_TAN_THIN_PRISM_FISHEYE", width=640, height=480,
        params=[190.0, 191.0, 320.5, 240.5, *K6, *P, *S],
    )  # fmt: skip
    X = rays(85.0)
    assert_matches_pycolmap(cam(), ref, X.numpy(), atol_uv=1e-9, atol_xy=1e-9)


def test_without_the_extra_terms_it_is_kannala_brandt_at_every_angle():
    k4 = [0.02, -0.004, 5e-4, -4e-5]
    f = cam(k=k4 + [0.0, 0.0], p=[0.0, 0.0], s=[0.0] * 4)
    K = torch.tensor([[190.0, 0, 320.0], [0, 191.0, 240.0], [0, 0, 1]], dtype=F64)
    kb = KannalaBrandt.from_K_d(K, torch.tensor(k4, dtype=F64), 640, 480)
    X = rays(min(float(kb.theta_max), math.radians(170)) * 180 / math.pi)
    torch.testing.assert_close(f.project(X), kb.project(X), atol=1e-10, rtol=0)
    assert torch.allclose(f.theta_max, kb.theta_max, atol=1e-9)
    uv, _ = kb.project(X)
    torch.testing.assert_close(f.unproject(uv)[0], kb.unproject(uv)[0], atol=1e-10, rtol=0)


coef = st.tuples(
    st.floats(-0.05, 0.05), st.floats(-0.01, 0.01), st.floats(-1e-3, 1e-3),
    st.floats(-1e-4, 1e-4), st.floats(-1e-5, 1e-5), st.floats(-1e-6, 1e-6),
)  # fmt: skip
small = st.floats(-5e-4, 5e-4)


@given(coef, st.tuples(small, small), st.tuples(small, small, small, small), st.integers(0, 99))
@settings(max_examples=40, deadline=None)
def test_round_trip_up_to_theta_max_past_90_degrees(k, p, s, seed):
    c = cam(k=list(k), p=list(p), s=list(s), theta_limit=math.radians(120))
    top = float(c.theta_max) * 180 / math.pi
    X = rays(top * 0.999, n=200, seed=seed)
    uv, valid = c.project(X)
    assert bool(valid.all())
    back, ok = c.unproject(uv)
    assert bool(ok.all())
    assert (back - X).norm(dim=-1).max() < 1e-9


def test_validity_behind_the_lens_and_past_theta_max():
    c = cam(theta_limit=math.radians(100))
    X = torch.tensor(
        [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [1.0, 0.0, -0.1], [1.0, 0.0, -0.5], [0.0, 0.0, -1.0]],
        dtype=F64,
    )
    _, valid = c.project(X)
    assert valid.tolist() == [True, True, True, False, False]  # 95.7 deg in, 116.6 deg out
    # a lens whose polynomial folds back: theta_max is where d' = 0, and nothing past it is valid
    fold = cam(k=[-0.25, 0.0, 0.0, 0.0, 0.0, 0.0], p=[0, 0], s=[0] * 4)
    expected = math.sqrt(1 / 0.75)  # 1 + 3 k0 t^2 = 0
    assert math.isclose(float(fold.theta_max), expected, rel_tol=1e-9)
    uv_edge, _ = fold.project(rays(expected * 180 / math.pi * 0.999, n=50))
    far = torch.tensor([[400.0, 240.0 + 300.0]], dtype=F64)
    assert bool(fold.unproject(uv_edge)[1].all()) and not bool(fold.unproject(far)[1].any())


def test_gradients_float64():
    c = cam()
    pts = (rays(80.0, n=6, seed=3) * 1.7).requires_grad_(True)
    params = {
        n: t.clone().requires_grad_(True) for n, t in c.params().items() if n != "theta_limit"
    }

    def project(points, *vals):
        cc = c.replace(**dict(zip(params, vals, strict=True)))
        return cc.project(points)[0]

    def unproject(uv, *vals):
        cc = c.replace(**dict(zip(params, vals, strict=True)))
        return cc.unproject(uv)[0]

    assert torch.autograd.gradcheck(project, (pts, *params.values()))
    uv = c.project(pts.detach())[0].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(unproject, (uv, *params.values()))


def test_the_optical_axis_and_the_centre_pixel_have_finite_gradients():
    c = cam()
    X = torch.tensor([[0.0, 0.0, 2.0]], dtype=F64, requires_grad=True)
    uv, valid = c.project(X)
    uv.sum().backward()
    assert bool(valid.all()) and torch.isfinite(X.grad).all()
    np.testing.assert_allclose(X.grad[0, :2].numpy(), [190.0 / 2, 191.0 / 2], rtol=1e-6)
    centre = torch.tensor([[320.0, 240.0]], dtype=F64, requires_grad=True)
    r, ok = c.unproject(centre)
    r.sum().backward()
    assert bool(ok.all()) and torch.isfinite(centre.grad).all()
    torch.testing.assert_close(r, torch.tensor([[0.0, 0.0, 1.0]], dtype=F64))


def test_float32_batches_and_resize():
    c32 = cam(dtype=torch.float32, batch=(3,))
    X = rays(90.0, n=100).to(torch.float32)
    uv, valid = c32.project(X[None].expand(3, -1, -1))
    back, ok = c32.unproject(uv)
    assert bool(valid.all() and ok.all())
    assert (back - X).norm(dim=-1).max() < 1e-5
    small = cam().resized(320, 240)
    uv_full, _ = cam().project(X.double())
    uv_small, _ = small.project(X.double())
    torch.testing.assert_close(uv_small, (uv_full + 0.5) / 2 - 0.5, atol=1e-9, rtol=0)
