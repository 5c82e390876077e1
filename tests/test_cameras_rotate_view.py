"""egogeom.cameras.rotate_view: the view of a camera turned about its centre, for any lens."""

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.cameras import (
    DoubleSphere,
    KannalaBrandt,
    equidistant,
    roll_rotation,
    rotate_view,
    rotated_view_grid,
)
from egogeom.se3 import axis_angle_to_matrix

F64 = torch.float64


def kb(W=64, H=48, cx=31.0, cy=24.5, fy_ratio=1.03):
    return KannalaBrandt(
        fx=torch.tensor(18.0, dtype=F64),
        fy=torch.tensor(18.0 * fy_ratio, dtype=F64),
        cx=cx,
        cy=cy,
        k=torch.tensor([0.02, -0.004, 0.0005, -4e-5], dtype=F64),
        skew=0.0,
        width=W,
        height=H,
    )


def test_identity_is_the_image_itself():
    cam = kb()
    img = torch.rand(2, 3, 48, 64, dtype=F64)
    out, valid = rotate_view(img, cam, torch.eye(3, dtype=F64))
    assert valid.shape == (2, 48, 64) and valid.any()
    torch.testing.assert_close(out[..., valid[0]], img[..., valid[0]], atol=1e-9, rtol=0)


@given(st.floats(-math.pi, math.pi))
@settings(max_examples=30, deadline=None)
def test_roll_of_a_symmetric_lens_is_the_plain_image_rotation(phi):
    # independent reference: for an equidistant lens with fx = fy, a roll about the optical axis
    # turns every pixel about the principal point by the same angle, at the same radius
    c = (31.5, 23.5)
    cam = equidistant(16.0, c[0], c[1], 64, 48).to(F64)
    uv, valid = rotated_view_grid(cam, roll_rotation(torch.tensor(phi, dtype=F64)))
    ys, xs = torch.meshgrid(
        torch.arange(48.0, dtype=F64), torch.arange(64.0, dtype=F64), indexing="ij"
    )
    dx, dy = xs - c[0], ys - c[1]
    ref = torch.stack(
        [
            c[0] + math.cos(phi) * dx - math.sin(phi) * dy,
            c[1] + math.sin(phi) * dx + math.cos(phi) * dy,
        ],
        -1,
    )
    torch.testing.assert_close(uv[valid], ref[valid], atol=1e-8, rtol=0)


axis_angle = st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-1.5, 1.5))


@given(axis_angle, st.floats(0.2, 1.4), st.floats(-math.pi, math.pi))
@settings(max_examples=40, deadline=None)
def test_a_point_lands_where_the_turned_camera_sees_it(w, theta, az):
    # X in the original frame has coordinates R^T X in the turned one; the turned camera's pixel
    # of R^T X must take its colour from the original pixel of X
    cam = kb()
    R = axis_angle_to_matrix(torch.tensor(w, dtype=F64))
    X = 1.7 * torch.tensor(
        [math.sin(theta) * math.cos(az), math.sin(theta) * math.sin(az), math.cos(theta)], dtype=F64
    )
    uv_turned, ok1 = cam.project((R.T @ X)[None])
    uv_orig, ok2 = cam.project(X[None])
    grid, valid = rotated_view_grid(cam, R)
    u, v = uv_turned[0]
    inside = 1 <= u <= cam.width - 2 and 1 <= v <= cam.height - 2
    if not (ok1[0] and ok2[0] and inside):
        return
    # bilinear read of the source grid at the (fractional) turned pixel
    j, i = int(math.floor(u)), int(math.floor(v))
    a, b = float(u) - j, float(v) - i
    if not valid[i : i + 2, j : j + 2].all():
        return
    g = (
        (1 - a) * (1 - b) * grid[i, j]
        + a * (1 - b) * grid[i, j + 1]
        + (1 - a) * b * grid[i + 1, j]
        + a * b * grid[i + 1, j + 1]
    )
    # the grid is smooth, so bilinear interpolation of it is close to the exact source pixel
    assert (g - uv_orig[0]).norm() < 0.05


def test_other_models_batches_and_a_moved_dot():
    cam = DoubleSphere(
        fx=20.0, fy=20.0, cx=31.5, cy=23.5, xi=-0.1, alpha=0.58, width=64, height=48
    ).to(F64)
    cams = cam.map_tensors(lambda t: t.expand(3))
    R = roll_rotation(torch.tensor([0.0, 0.5, -1.0], dtype=F64))
    img = torch.zeros(3, 1, 48, 64, dtype=F64)
    X = torch.tensor([0.3, 0.2, 1.0], dtype=F64)
    u, v = cam.project(X[None])[0][0].round().long().tolist()
    img[:, :, v, u] = 1.0
    out, valid = rotate_view(img, cams, R)
    assert out.shape == img.shape and valid.shape == (3, 48, 64)
    for k in range(3):
        # the dot moves to the turned camera's pixel of the same point
        target = cam.project((R[k].T @ X)[None])[0][0]
        peak = torch.nonzero(out[k, 0] == out[k, 0].max())[0].flip(0).to(F64)
        assert (peak - target).norm() < 1.5


def test_bad_input():
    cam = kb()
    with pytest.raises(ValueError, match="images"):
        rotate_view(torch.rand(3, 10, 10, dtype=F64), cam, torch.eye(3, dtype=F64))
    with pytest.raises(ValueError, match="R"):
        rotated_view_grid(cam, torch.eye(4, dtype=F64))
    with pytest.raises(TypeError, match="camera"):
        rotated_view_grid("cam", torch.eye(3, dtype=F64))  # type: ignore[arg-type]
