"""Camera resection: a lens and its pose from 3D points and their pixels, with or without depths."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.cameras import Fisheye624, KannalaBrandt
from egogeom.cameras.resection import resect

F64 = torch.float64


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _scene(seed: int, model: type, n: int = 80, max_deg: float = 100.0):
    """A random lens and pose, points in the body frame within ``max_deg`` of the axis."""
    rng = np.random.default_rng(seed)
    W, H = 320, 240
    common = dict(
        fx=torch.tensor(rng.uniform(90, 130), dtype=F64),
        fy=torch.tensor(rng.uniform(90, 130), dtype=F64),
        cx=torch.tensor(W / 2 + rng.uniform(-8, 8), dtype=F64),
        cy=torch.tensor(H / 2 + rng.uniform(-8, 8), dtype=F64),
        width=W,
        height=H,
    )
    if model is Fisheye624:
        k = [rng.uniform(-0.05, 0.05), rng.uniform(-0.02, 0.02), 0.005, -0.002, 0.0005, 0.0]
        cam = Fisheye624(
            k=torch.tensor(k, dtype=F64),
            p=torch.tensor(rng.uniform(-1e-3, 1e-3, 2), dtype=F64),
            s=torch.tensor(rng.uniform(-1e-3, 1e-3, 4), dtype=F64),
            **common,
        )
    else:
        k = [rng.uniform(-0.05, 0.05), rng.uniform(-0.01, 0.01), 0.001, -0.0005]
        cam = KannalaBrandt(k=torch.tensor(k, dtype=F64), skew=torch.zeros((), dtype=F64), **common)
    theta = np.radians(rng.uniform(0, max_deg, n))
    phi = rng.uniform(-np.pi, np.pi, n)
    rays = np.c_[np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]
    pc = rays * rng.uniform(0.3, 2.0, (n, 1))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = _rotation(rng), rng.uniform(-0.3, 0.3, 3)
    X = (pc - T[:3, 3]) @ T[:3, :3]  # body-frame points: pc = R X + t
    uv, valid = cam.project(torch.from_numpy(pc))
    assert bool(valid.all())
    return cam, T, X, uv.numpy(), pc[:, 2]


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000), with_depth=st.booleans())
def test_resect_recovers_a_fisheye624_lens_and_pose(seed, with_depth):
    cam, T, X, uv, z = _scene(seed, Fisheye624)
    out = resect(X, uv, width=320, height=240, depth=z if with_depth else None)
    assert out.rms_px < 1e-6 and out.n_points == len(X)
    np.testing.assert_allclose(out.T_cam_body, T, atol=1e-7)
    for name in ("fx", "fy", "cx", "cy", "k", "p", "s"):
        torch.testing.assert_close(getattr(out.camera, name), getattr(cam, name), atol=1e-5, rtol=0)


def test_resect_fits_kannala_brandt_too_and_depth_units_do_not_matter():
    cam, T, X, uv, z = _scene(7, KannalaBrandt)
    out = resect(X, uv, width=320, height=240, depth=100.0 * z, model=KannalaBrandt)  # depth in cm
    assert isinstance(out.camera, KannalaBrandt) and out.rms_px < 1e-6
    np.testing.assert_allclose(out.T_cam_body, T, atol=1e-7)
    torch.testing.assert_close(out.camera.k, cam.k, atol=1e-6, rtol=0)


def test_resect_reports_the_noise_it_cannot_fit():
    cam, T, X, uv, z = _scene(3, Fisheye624)
    noisy = uv + np.random.default_rng(0).normal(0, 0.5, uv.shape)  # 0.5 px per coordinate
    out = resect(X, noisy, width=320, height=240, depth=z)
    # sigma sqrt(2) sqrt(1 - p / 2M) = 0.66 px expected after fitting p = 22 parameters
    assert 0.55 < out.rms_px < 0.75
    np.testing.assert_allclose(out.T_cam_body[:3, 3], T[:3, 3], atol=0.02)


def test_bad_input_is_refused():
    cam, T, X, uv, z = _scene(1, Fisheye624, n=20)
    with pytest.raises(ValueError, match=r"points must have shape \(M, 3\)"):
        resect(X[:, :2], uv, width=320, height=240)
    with pytest.raises(ValueError, match="20 points but 19 pixels"):
        resect(X, uv[:19], width=320, height=240)
    with pytest.raises(ValueError, match="at least 12 points"):
        resect(X[:5], uv[:5], width=320, height=240)
    bad = uv.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="uv holds NaN"):
        resect(X, bad, width=320, height=240)
    with pytest.raises(ValueError, match=r"depth must have shape \(20,\)"):
        resect(X, uv, width=320, height=240, depth=z[:7])
    with pytest.raises(ValueError, match="model must be"):
        resect(X, uv, width=320, height=240, model=torch.nn.Module)  # type: ignore[arg-type]
