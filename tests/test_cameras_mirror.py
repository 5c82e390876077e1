"""CameraModel.mirrored: the exact camera of the left-right mirrored image, for every model."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.cameras import (
    EUCM,
    FOV,
    UCM,
    DoubleSphere,
    Fisheye624,
    KannalaBrandt,
    OCam,
    Pinhole,
    ThinPrismFisheye,
)

F64 = torch.float64
W, H = 128, 120
M = torch.tensor([-1.0, 1.0, 1.0], dtype=F64)


def _t(*v):
    return [torch.tensor(x, dtype=F64) for x in v]


def camera(name):
    """A camera of each model with off-centre principal point and the asymmetric terms set
    (skew, tangential and prism terms, OCam's affine), so a wrong sign shows."""
    fx, fy, cx, cy = _t(70.0, 72.0, 60.3, 57.9)
    if name == "kb":
        (k,) = _t([0.03, -0.006, 0.001, -1e-4])
        return KannalaBrandt(
            fx=fx, fy=fy, cx=cx, cy=cy, k=k, skew=torch.tensor(0.8, dtype=F64), width=W, height=H
        )
    if name == "pinhole":
        return Pinhole(fx, fy, cx, cy, width=W, height=H)
    if name == "ds":
        return DoubleSphere(fx, fy, cx, cy, *_t(-0.15, 0.58), width=W, height=H)
    if name == "ucm":
        return UCM(fx, fy, cx, cy, *_t(0.62), width=W, height=H)
    if name == "eucm":
        return EUCM(fx, fy, cx, cy, *_t(0.6, 1.05), width=W, height=H)
    if name == "f624":
        k, p, s = _t([0.02, -0.004, 1e-3, 0, 0, 0], [2e-3, -1e-3], [1e-3, -5e-4, 8e-4, 2e-4])
        return Fisheye624(fx=fx, fy=fy, cx=cx, cy=cy, k=k, p=p, s=s, width=W, height=H)
    if name == "fov":
        return FOV(fx, fy, cx, cy, *_t(0.9), width=W, height=H)
    if name == "prism":
        k, p, s = _t([0.02, -0.004, 1e-3, 0], [2e-3, -1e-3], [1e-3, -5e-4])
        return ThinPrismFisheye(fx=fx, fy=fy, cx=cx, cy=cy, k=k, p=p, s=s, width=W, height=H)
    xc, yc, c, d, e, a, b, r = _t(
        61.2, 58.4, 1.02, 0.015, -0.01, [-50.0, 0.0, 1e-3], [40.0, 30.0, 2.0], 64.0
    )
    return OCam(xc=xc, yc=yc, c=c, d=d, e=e, poly_c2w=a, poly_w2c=b, radius=r, width=W, height=H)


NAMES = ["kb", "pinhole", "ds", "ucm", "eucm", "f624", "prism", "fov", "ocam"]
coords = st.floats(-1.0, 1.0, allow_nan=False)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=40, deadline=None)
@given(x=coords, y=coords, z=st.floats(-0.5, 1.0, allow_nan=False))
def test_mirrored_projects_the_mirrored_point_to_the_mirrored_pixel(name, x, y, z):
    cam = camera(name)
    mir = cam.mirrored()
    X = torch.tensor([[x, y, z + 1e-3]], dtype=F64)  # z > -0.5: some points behind the lens
    uv, ok = cam.project(X)
    uv_m, ok_m = mir.project(X * M)
    assert bool(ok_m[0]) == bool(ok[0])
    if ok[0]:
        torch.testing.assert_close(uv_m[0, 0], (W - 1) - uv[0, 0], atol=1e-7, rtol=0)
        torch.testing.assert_close(uv_m[0, 1], uv[0, 1], atol=1e-7, rtol=0)
        rays, ok_r = cam.unproject(uv)
        rays_m, ok_rm = mir.unproject(uv_m)
        assert bool(ok_r[0]) == bool(ok_rm[0])
        if ok_r[0]:
            torch.testing.assert_close(rays_m, rays * M, atol=1e-7, rtol=0)


@pytest.mark.parametrize("name", NAMES)
def test_mirroring_twice_is_the_identity_and_a_batch_mirrors_elementwise(name):
    cam = camera(name)
    twice = cam.mirrored().mirrored()
    for n, t in cam.params().items():
        torch.testing.assert_close(getattr(twice, n), t, atol=1e-12, rtol=0)
    batch = type(cam).stack([cam, cam.mirrored()], 0)
    mb = batch.mirrored()
    for n in cam.params():
        torch.testing.assert_close(getattr(mb, n)[0], getattr(cam.mirrored(), n))
        torch.testing.assert_close(getattr(mb, n)[1], getattr(cam, n), atol=1e-12, rtol=0)
