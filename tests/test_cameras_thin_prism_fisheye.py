"""Thin-prism fisheye (COLMAP THIN_PRISM_FISHEYE): pycolmap, KB reduction, round trips past 90
degrees, gradients, the mirrored camera, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.cameras import KannalaBrandt, ThinPrismFisheye, camera_from_dict
from tests.colmap_reference import assert_matches_pycolmap

F64 = torch.float64
K4 = [0.02, -0.004, 5e-4, -4e-5]
P = [2e-3, -3e-3]
S = [1.5e-3, -2.5e-3]


def cam(k=K4, p=P, s=S, dtype=F64, theta_limit=math.pi):
    t = lambda v: torch.tensor(v, dtype=dtype)  # noqa: E731
    return ThinPrismFisheye(
        fx=t(190.0), fy=t(191.0), cx=t(320.0), cy=t(240.0), k=t(k), p=t(p), s=t(s),
        width=640, height=480, theta_limit=theta_limit,
    )  # fmt: skip


def angle(a, b):
    """The angle between unit rays, exact near 0 (arccos is not)."""
    return torch.atan2(torch.linalg.cross(a, b).norm(dim=-1), (a * b).sum(-1))


def rays(max_deg, n=300, seed=0, min_deg=0.0):
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(min_deg, max_deg, n))
    ph = rng.uniform(-np.pi, np.pi, n)
    return torch.from_numpy(
        np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    )


def test_matches_pycolmap_thin_prism_fisheye():
    pycolmap = pytest.importorskip("pycolmap")
    k1, k2, k3, k4 = K4
    ref = pycolmap.Camera(
        model="THIN_PRISM_FISHEYE", width=640, height=480,
        params=[190.0, 191.0, 320.5, 240.5, k1, k2, *P, k3, k4, *S],
    )  # fmt: skip
    X = rays(85.0)
    assert_matches_pycolmap(cam(), ref, X.numpy(), atol_uv=1e-9, atol_xy=1e-9)


def test_without_the_extra_terms_it_is_kannala_brandt_at_every_angle():
    kb = KannalaBrandt(
        fx=torch.tensor(190.0, dtype=F64), fy=torch.tensor(191.0, dtype=F64),
        cx=torch.tensor(320.0, dtype=F64), cy=torch.tensor(240.0, dtype=F64),
        k=torch.tensor(K4, dtype=F64), skew=torch.zeros((), dtype=F64), width=640, height=480,
    )  # fmt: skip
    ours = cam(p=[0.0, 0.0], s=[0.0, 0.0])
    X = rays(170.0, seed=1)
    (a, va), (b, vb) = ours.project(X), kb.project(X)
    assert torch.equal(va, vb)
    torch.testing.assert_close(a, b, atol=1e-10, rtol=0)
    torch.testing.assert_close(ours.theta_max, kb.theta_max)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    p=st.tuples(*(st.floats(-3e-3, 3e-3),) * 2),
    s=st.tuples(*(st.floats(-3e-3, 3e-3),) * 2),
)
def test_round_trip_to_110_degrees(seed, p, s):
    c = cam(p=list(p), s=list(s))
    X = rays(110.0, n=200, seed=seed)
    uv, valid = c.project(X)
    back, ok = c.unproject(uv)
    assert bool(valid.all() and ok.all())
    assert float(angle(back, X).max()) < 1e-10


def test_float32_round_trip():
    c = cam(dtype=torch.float32)
    X = rays(110.0, seed=3).float()
    uv, _ = c.project(X)
    back, ok = c.unproject(uv)
    assert bool(ok.all())
    assert float(angle(back, X).max()) < 1e-5


def test_gradients_of_project_and_unproject():
    X = (rays(100.0, n=6, seed=5) * 1.3).requires_grad_()
    names = ("fx", "fy", "cx", "cy", "k", "p", "s")
    base = cam()
    vals = [getattr(base, n).clone().requires_grad_() for n in names]

    def build(*v):
        return ThinPrismFisheye(**dict(zip(names, v, strict=True)), width=640, height=480)

    assert torch.autograd.gradcheck(lambda x, *v: build(*v).project(x)[0], (X, *vals))
    uv = base.project(X.detach())[0].requires_grad_()
    assert torch.autograd.gradcheck(lambda u, *v: build(*v).unproject(u)[0], (uv, *vals))


def test_validity_edges_and_the_mirrored_camera():
    c = cam(k=[-0.06, 0.0, 0.0, 0.0])  # the radial part folds: theta_max < pi
    tm = float(c.theta_max)
    assert 1.0 < tm < math.pi
    inside = torch.tensor([[math.sin(tm - 1e-3), 0.0, math.cos(tm - 1e-3)]], dtype=F64)
    beyond = torch.tensor([[math.sin(tm + 1e-2), 0.0, math.cos(tm + 1e-2)]], dtype=F64)
    assert bool(c.project(inside)[1].all()) and not bool(c.project(beyond)[1].any())
    origin = torch.zeros(1, 3, dtype=F64)
    assert not bool(c.project(origin)[1].any())
    uv, ok = c.unproject(torch.tensor([[1e5, 1e5]], dtype=F64))  # far outside: refused
    assert not bool(ok.any()) and torch.equal(uv, torch.tensor([[0.0, 0.0, 1.0]], dtype=F64))
    axis = c.project(torch.tensor([[0.0, 0.0, 1.0]], dtype=F64))[0]
    torch.testing.assert_close(axis, torch.tensor([[320.0, 240.0]], dtype=F64))
    # the mirrored camera sees the mirrored point at the mirrored pixel
    m = cam().mirrored()
    X = rays(100.0, n=50, seed=9)
    uv = cam().project(X)[0]
    flip = X * torch.tensor([-1.0, 1.0, 1.0], dtype=F64)
    uv_m = m.project(flip)[0]
    torch.testing.assert_close(uv_m[:, 0], 639.0 - uv[:, 0], atol=1e-9, rtol=0)
    torch.testing.assert_close(uv_m[:, 1], uv[:, 1], atol=1e-9, rtol=0)
    # and round-trips through its dict form
    again = camera_from_dict(cam().to_dict())
    assert isinstance(again, ThinPrismFisheye)
    torch.testing.assert_close(again.project(X)[0], uv)
    with pytest.raises(ValueError, match="focal lengths"):
        cam().replace(fx=torch.tensor(-1.0, dtype=F64))
