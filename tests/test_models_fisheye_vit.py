"""egogeom_models.nn.fisheye_vit: tangent-plane patch grids, sampling, the ViT front end."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom.cameras import KannalaBrandt, Pinhole
from egogeom.synth.rig import fisheye_camera
from egogeom_models.nn import FisheyeViT, FisheyeViTConfig, sample_patches, tangent_patch_grid
from egogeom_models.nn.fisheye_vit import _tangent_basis

DT = torch.float64


def _coord_image(W, H, B=1):
    """Channels (u, v, 1): each pixel holds its own coordinates."""
    v, u = torch.meshgrid(torch.arange(H, dtype=DT), torch.arange(W, dtype=DT), indexing="ij")
    return torch.stack([u, v, torch.ones_like(u)], 0).expand(B, 3, H, W).clone()


def test_patches_sample_the_pixels_the_camera_projects_to():
    cam = fisheye_camera(96, 80, fov=math.radians(190.0))
    g, P = 6, 5
    pg = tangent_patch_grid(cam, g, P)
    N = g * g
    assert (
        pg.uv.shape == (N, P, P, 2)
        and pg.centre_uv.shape == (N, 2)
        and pg.centre_rays.shape == (N, 3)
    )
    img = _coord_image(96, 80)
    patches = sample_patches(img, pg.uv[None], pg.valid[None])[0]  # (N, 3, P, P)
    assert patches.shape == (N, 3, P, P)
    uv = pg.uv
    interior = (
        pg.valid & (uv[..., 0] >= 0) & (uv[..., 0] <= 95) & (uv[..., 1] >= 0) & (uv[..., 1] <= 79)
    )
    assert interior.float().mean() > 0.5
    # bilinear sampling of a linear image is exact: each sample holds the pixel it was taken at
    torch.testing.assert_close(patches[:, 0][interior], uv[..., 0][interior], atol=1e-9, rtol=0)
    torch.testing.assert_close(patches[:, 1][interior], uv[..., 1][interior], atol=1e-9, rtol=0)
    # the centre sample of each patch is the pixel where the camera projects the token's ray,
    # which is the token's pixel-grid centre
    c = P // 2
    uvc, ok = cam.project(pg.centre_rays)
    m = pg.centre_valid
    torch.testing.assert_close(uv[:, c, c][m], uvc[m], atol=1e-6, rtol=0)
    torch.testing.assert_close(uvc[m], pg.centre_uv[m], atol=1e-6, rtol=0)
    torch.testing.assert_close(patches[:, 0, c, c][m], pg.centre_uv[m, 0], atol=1e-6, rtol=0)
    # the corners of a square image lie outside the 190-degree circle: masked
    assert not pg.centre_valid[0] and pg.centre_valid[N // 2 + g // 2]
    # invalid points read zero (channel 2 is 1 wherever sampled inside)
    assert (patches[:, 2][~pg.valid] == 0).all()


def test_patch_points_lie_on_tangent_planes_and_tile():
    cam = fisheye_camera(64, fov=math.radians(190.0))
    g, P = 4, 4
    pg = tangent_patch_grid(cam, g, P)
    d = pg.centre_rays[:, None, None, :]
    off = pg.tangent - d
    torch.testing.assert_close((off * d).sum(-1), torch.zeros_like(off[..., 0]), atol=1e-12, rtol=0)
    # neighbouring patches tile: along the central rows the outer sample rays of two horizontal
    # neighbours are about one sample spacing apart (neither a gap nor an overlap); equal tangent
    # steps shrink in angle by 1 / (1 + t^2) towards a patch's edge, hence ratios up to ~1.2.
    # (Off the central rows the tangent axes turn against the neighbour direction and patches
    # overlap a little: tokens are an approximate tiling, as in FisheyeViT.)
    n = torch.nn.functional.normalize
    for row in (g // 2 - 1, g // 2):
        for col in range(g - 1):
            i = row * g + col
            if not (pg.centre_valid[i] and pg.centre_valid[i + 1]):
                continue
            a, a2, b = (
                n(pg.tangent[i, P // 2, -1], dim=-1),
                n(pg.tangent[i, P // 2, -2], dim=-1),
                n(pg.tangent[i + 1, P // 2, 0], dim=-1),
            )
            gap, step = torch.acos((a * b).sum()), torch.acos((a * a2).sum())
            assert 0.8 < float(gap / step) < 1.35, (row, col, float(gap / step))
    # the centre spacing is twice the angle from a centre to its patch's edge
    i = (g // 2) * g + 1
    spacing = torch.acos((pg.centre_rays[i] * pg.centre_rays[i + 1]).sum())
    edge = (
        torch.acos((pg.centre_rays[i] * n(pg.tangent[i, P // 2, -1], dim=-1)).sum()) * P / (P - 1)
    )
    assert abs(float(spacing / (2 * edge)) - 1.0) < 0.15


def test_centre_patch_of_a_pinhole_is_an_upright_regular_pixel_grid():
    """A perspective camera sees a tangent plane at its optical axis as an affine pixel grid: the
    patch is the undistorted, upright image (columns along +u, rows along +v)."""
    S, g, P = 63, 3, 7
    cam = Pinhole(
        fx=torch.tensor(40.0, dtype=DT),
        fy=torch.tensor(40.0, dtype=DT),
        cx=torch.tensor(31.0, dtype=DT),
        cy=torch.tensor(31.0, dtype=DT),
        width=S,
        height=S,
    )
    pg = tangent_patch_grid(cam, g, P)
    uv = pg.uv[g * g // 2]  # the centre token, (P, P, 2)
    du = uv[:, 1:, 0] - uv[:, :-1, 0]
    dv = uv[1:, :, 1] - uv[:-1, :, 1]
    torch.testing.assert_close(du, du[0, 0].expand_as(du), atol=1e-9, rtol=0)
    torch.testing.assert_close(dv, dv[0, 0].expand_as(dv), atol=1e-9, rtol=0)
    assert du[0, 0] > 0 and dv[0, 0] > 0
    torch.testing.assert_close(
        uv[:, :, 1] - uv[:, :1, 1], torch.zeros(P, P, dtype=DT), atol=1e-9, rtol=0
    )
    # the patch spans one grid cell (S / g pixels) on the image
    torch.testing.assert_close(du[0, 0] * P, torch.tensor(S / g, dtype=DT), atol=1e-2, rtol=0)


@given(theta=st.floats(0.0, 3.0), phi=st.floats(-math.pi, math.pi))
def test_tangent_basis_is_orthonormal_and_right_handed(theta, phi):
    d = torch.tensor(
        [math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)],
        dtype=DT,
    )
    e1, e2 = _tangent_basis(d)
    M = torch.stack([e1, e2, d], -1)
    torch.testing.assert_close(M.T @ M, torch.eye(3, dtype=DT), atol=1e-9, rtol=0)
    assert torch.det(M) > 0
    assert torch.isfinite(e1).all() and torch.isfinite(e2).all()


def test_sample_patches_gradcheck_and_errors():
    cam = fisheye_camera(16, fov=math.radians(180.0))
    pg = tangent_patch_grid(cam, 2, 3)
    img = torch.rand(1, 3, 16, 16, dtype=DT, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda x: sample_patches(x, pg.uv[None], pg.valid[None]), (img,)
    )
    with pytest.raises(ValueError, match="uv"):
        sample_patches(img, pg.uv, pg.valid)
    with pytest.raises(ValueError, match="grid"):
        tangent_patch_grid(cam, 0, 3)
    with pytest.raises(TypeError, match="camera"):
        tangent_patch_grid("cam", 2, 3)  # type: ignore[arg-type]


def test_fisheye_vit_shapes_masks_and_per_sample_cameras():
    torch.manual_seed(0)
    cams = KannalaBrandt.stack(
        [
            fisheye_camera(64, fov=math.radians(190.0), dtype=torch.float32),
            fisheye_camera(64, fov=math.radians(170.0), dtype=torch.float32),
        ],
        0,
    )
    vit = FisheyeViT(
        FisheyeViTConfig(grid=4, patch=8, dim=32, depth=2, heads=4), num_joints=5, depth_init=0.9
    )
    out = vit(torch.randn(2, 3, 64, 64), cams)
    assert out.heatmaps.shape == out.depthmaps.shape == (2, 5, 4, 4)
    assert out.grid.uv.shape == (2, 16, 8, 8, 2)
    masked = ~out.grid.centre_valid.reshape(2, 1, 4, 4).expand(2, 5, 4, 4)
    assert masked.any() and (out.heatmaps[masked] == -1e4).all()
    assert torch.isfinite(out.heatmaps).all() and torch.isfinite(out.depthmaps).all()
    assert (out.depthmaps[~masked] - 0.9).abs().max() < 0.1
    with pytest.raises(ValueError, match="image size"):
        vit(torch.randn(2, 3, 32, 32), cams)
