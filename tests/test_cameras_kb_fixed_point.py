"""KannalaBrandt.unproject_fixed_point: the FRAME reference code's approximate inverse."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.cameras import KannalaBrandt, equidistant
from egogeom.synth.rig import fisheye_camera

F64 = torch.float64


def _lens(k1: float, k2: float) -> KannalaBrandt:
    return KannalaBrandt(
        fx=torch.tensor(80.0, dtype=F64),
        fy=torch.tensor(82.0, dtype=F64),
        cx=torch.tensor(127.0, dtype=F64),
        cy=torch.tensor(129.0, dtype=F64),
        k=torch.tensor([k1, k2, 0.0, 0.0], dtype=F64),
        skew=torch.tensor(0.0, dtype=F64),
        width=256,
        height=256,
    )


def _pixels_at(cam: KannalaBrandt, theta: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
    rays = torch.stack([theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()], -1)
    uv, valid = cam.project(rays)
    assert bool(valid.all())
    return uv


@settings(max_examples=60, deadline=None)
@given(
    k1=st.floats(-0.04, 0.04),
    k2=st.floats(-0.004, 0.004),
    theta_deg=st.floats(0.5, 80.0),
    phi=st.floats(-math.pi, math.pi),
    z=st.floats(0.05, 5.0),
)
def test_converged_fixed_point_is_the_exact_z_inverse(k1, k2, theta_deg, phi, z) -> None:
    """On lenses where the iteration contracts, enough steps give the exact z-depth point."""
    cam = _lens(k1, k2)
    uv = _pixels_at(
        cam, torch.tensor([math.radians(theta_deg)], dtype=F64), torch.tensor([phi], dtype=F64)
    )
    depth = torch.tensor([z], dtype=F64)
    approx, ok = cam.unproject_fixed_point(uv, depth, steps=80)
    exact, ok_exact = cam.unproject_depth(uv, depth, kind="z")
    assert bool(ok.all()) and bool(ok_exact.all())
    torch.testing.assert_close(approx, exact, rtol=1e-9, atol=1e-9 * z)


def test_zero_steps_is_the_equidistant_reading() -> None:
    """Without steps theta = theta_d: the point an equidistant lens (k = 0) would give."""
    cam = _lens(0.03, -0.002)
    eq = equidistant(cam.fx, cam.cx, cam.cy, 256, 256, fy=cam.fy)
    uv = torch.tensor([[150.0, 100.0], [60.0, 170.0]], dtype=F64)
    depth = torch.tensor([1.0, 2.0], dtype=F64)
    p0, _ = cam.unproject_fixed_point(uv, depth, steps=0)
    pe, _ = eq.unproject_depth(uv, depth, kind="z")
    torch.testing.assert_close(p0, pe, rtol=1e-12, atol=1e-12)


def test_on_axis_and_past_ninety_degrees() -> None:
    cam = fisheye_camera(256, dtype=F64)  # 190 degrees
    theta = torch.tensor(
        [0.0, math.radians(89.0), math.radians(91.0), math.radians(94.0)], dtype=F64
    )
    uv = _pixels_at(cam, theta, torch.zeros(4, dtype=F64))
    p, valid = cam.unproject_fixed_point(uv, torch.full((4,), 2.0, dtype=F64))
    assert valid.tolist() == [True, True, False, False]
    torch.testing.assert_close(p[0], torch.tensor([0.0, 0.0, 2.0], dtype=F64))
    # past 90 degrees tan changes sign: the point lands mirrored in front of the camera
    assert float(p[2, 0]) < 0 < float(uv[2, 0] - cam.cx)


def test_non_positive_depth_is_invalid_and_shapes_broadcast() -> None:
    cam = fisheye_camera(64, dtype=F64)
    uv = torch.tensor([[[30.0, 30.0], [40.0, 20.0]]], dtype=F64).expand(3, 2, 2)
    depth = torch.tensor([1.0, -1.0], dtype=F64)  # shared by the 3 batch entries
    p, valid = cam.unproject_fixed_point(uv, depth)
    assert p.shape == (3, 2, 3) and valid.tolist() == [[True, False]] * 3
    with pytest.raises(ValueError, match="depth_z"):
        cam.unproject_fixed_point(uv, torch.ones(5, dtype=F64))
    with pytest.raises(ValueError, match="steps"):
        cam.unproject_fixed_point(uv, depth, steps=-1)


def test_gradients_through_the_steps() -> None:
    cam = fisheye_camera(128, dtype=F64)
    uv = torch.tensor([[70.0, 50.0], [20.0, 90.0]], dtype=F64, requires_grad=True)
    depth = torch.tensor([0.7, 1.3], dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: cam.unproject_fixed_point(a, b)[0], (uv, depth))


def test_frame_lens_five_steps_agree_with_exact_below_ninety_degrees() -> None:
    """The measured claim of docs/cameras.md: on the 190-degree lens the reference's five steps
    are exact to far below a pixel wherever a z-depth exists (theta < 90 degrees)."""
    cam = fisheye_camera(256, dtype=F64)
    theta = torch.linspace(0.0, math.radians(89.5), 400, dtype=F64)
    uv = _pixels_at(cam, theta, torch.full_like(theta, 0.7))
    depth = torch.ones_like(theta)
    approx, ok = cam.unproject_fixed_point(uv, depth)
    exact, _ = cam.unproject_depth(uv, depth, kind="z")
    assert bool(ok.all())
    lateral = (approx[:, :2] - exact[:, :2]).norm(dim=-1) / exact[:, :2].norm(dim=-1).clamp_min(
        1e-9
    )
    assert float(lateral.max()) < 1e-8
