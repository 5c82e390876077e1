"""The FOV camera (Devernay-Faugeras; COLMAP FOV): pycolmap, round trips to 170 degrees,
gradients, the pinhole limit, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.cameras import FOV, Pinhole, camera_from_dict
from tests.colmap_reference import assert_matches_pycolmap

F64 = torch.float64


def cam(omega=0.9, dtype=F64, theta_limit=math.pi):
    t = lambda v: torch.tensor(v, dtype=dtype)  # noqa: E731
    return FOV(
        t(250.0), t(252.0), t(320.0), t(240.0), omega=t(omega), width=640, height=480,
        theta_limit=theta_limit,
    )  # fmt: skip


def rays(max_deg, n=300, seed=0):
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(0.0, max_deg, n))
    ph = rng.uniform(-np.pi, np.pi, n)
    return torch.from_numpy(
        np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    )


def angle(a, b):
    return torch.atan2(torch.linalg.cross(a, b).norm(dim=-1), (a * b).sum(-1))


def test_matches_pycolmap_fov():
    pycolmap = pytest.importorskip("pycolmap")
    ref = pycolmap.Camera(
        model="FOV", width=640, height=480, params=[250.0, 252.0, 320.5, 240.5, 0.9]
    )
    X = rays(85.0)
    assert_matches_pycolmap(cam(), ref, X.numpy(), atol_uv=1e-7, atol_xy=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), omega=st.floats(0.05, 3.0))
def test_round_trip_to_170_degrees(seed, omega):
    c = cam(omega)
    X = rays(170.0, n=200, seed=seed) * 2.5
    uv, valid = c.project(X)
    back, ok = c.unproject(uv)
    assert bool(valid.all() and ok.all())
    assert float(angle(back, X / X.norm(dim=-1, keepdim=True)).max()) < 1e-10
    # the radius grows with the angle: no fold anywhere
    th = torch.linspace(0.0, math.pi * 0.999, 500, dtype=F64)
    uvr = c.project(torch.stack([torch.sin(th), 0 * th, torch.cos(th)], -1))[0]
    assert bool((torch.diff(uvr[:, 0]) > 0).all())


def test_float32_round_trip_and_the_pinhole_limit():
    c = cam(dtype=torch.float32)
    X = rays(150.0, seed=3).float()
    back, ok = c.unproject(c.project(X)[0])
    assert bool(ok.all()) and float(angle(back, X).max()) < 1e-5
    tiny = cam(omega=1e-6)
    pin = Pinhole(*(torch.tensor(v, dtype=F64) for v in (250.0, 252.0, 320.0, 240.0)), 640, 480)
    X = rays(60.0, seed=4)
    torch.testing.assert_close(tiny.project(X)[0], pin.project(X)[0], atol=1e-6, rtol=0)


def test_gradients_and_the_optical_axis():
    X = (rays(120.0, n=6, seed=5) * 1.7).requires_grad_()
    vals = [
        torch.tensor(v, dtype=F64, requires_grad=True) for v in (250.0, 252.0, 320.0, 240.0, 0.9)
    ]

    def build(fx, fy, cx, cy, w):
        return FOV(fx, fy, cx, cy, omega=w, width=640, height=480)

    assert torch.autograd.gradcheck(lambda x, *v: build(*v).project(x)[0], (X, *vals))
    uv = cam().project(X.detach())[0].requires_grad_()
    assert torch.autograd.gradcheck(lambda u, *v: build(*v).unproject(u)[0], (uv, *vals))
    centre = torch.tensor([[0.0, 0.0, 1.0]], dtype=F64, requires_grad=True)
    uv0 = cam().project(centre)[0]
    torch.testing.assert_close(uv0.detach(), torch.tensor([[320.0, 240.0]], dtype=F64))
    (g,) = torch.autograd.grad(uv0.sum(), centre)
    assert bool(torch.isfinite(g).all())
    pix = torch.tensor([[320.0, 240.0]], dtype=F64, requires_grad=True)
    ray = cam().unproject(pix)[0]
    (g,) = torch.autograd.grad(ray.sum(), pix)
    assert bool(torch.isfinite(g).all())


def test_validity_limits_mirror_and_bad_parameters():
    c = cam(theta_limit=math.radians(100.0))
    inside = rays(99.0, n=50, seed=6)
    assert bool(c.project(inside)[1].all())
    beyond = torch.tensor([[math.sin(1.8), 0.0, math.cos(1.8)]], dtype=F64)
    assert not bool(c.project(beyond)[1].any())
    uv_far = torch.tensor([[320.0 + 250.0 * math.pi / 0.9 * 1.01, 240.0]], dtype=F64)
    assert not bool(cam().unproject(uv_far)[1].any())  # past the 180 degree radius
    m = cam().mirrored()
    X = rays(150.0, n=40, seed=7)
    uv = cam().project(X)[0]
    uv_m = m.project(X * torch.tensor([-1.0, 1.0, 1.0], dtype=F64))[0]
    torch.testing.assert_close(uv_m[:, 0], 639.0 - uv[:, 0], atol=1e-9, rtol=0)
    again = camera_from_dict(cam().to_dict())
    assert isinstance(again, FOV)
    torch.testing.assert_close(again.project(X)[0], uv)
    for w in (0.0, -0.3, math.pi):
        with pytest.raises(ValueError, match="omega"):
            cam(omega=w)
