"""The shared camera interface, exercised through the pinhole model."""

import pytest
import torch

from egogeom.cameras import CameraModel, Pinhole, camera_from_dict


def make(batch=()):
    f = torch.full(batch, 100.0, dtype=torch.float64)
    return Pinhole(fx=f, fy=f * 1.1, cx=31.5, cy=30.0, width=64, height=60)


def test_batch_broadcasting_and_indexing():
    cams = make((3,))
    assert cams.batch_shape == (3,)
    assert cams.cx.shape == (3,) and cams.dtype == torch.float64
    pts = torch.randn(3, 7, 3, dtype=torch.float64)
    pts[..., 2] = pts[..., 2].abs() + 0.5
    uv, valid = cams.project(pts)
    assert uv.shape == (3, 7, 2) and valid.all()
    uv0, _ = cams[0].project(pts[0])
    torch.testing.assert_close(uv0, uv[0])


def test_dict_round_trip_and_registry():
    cams = make((2,))
    back = camera_from_dict(cams.to_dict())
    assert isinstance(back, Pinhole)
    for n, t in cams.params().items():
        torch.testing.assert_close(getattr(back, n).to(t.dtype), t)


def test_intrinsics_ops_compose():
    cam = make()
    pts = torch.tensor([[0.1, -0.2, 1.0], [0.3, 0.1, 2.0]], dtype=torch.float64)
    uv, _ = cam.project(pts)
    uv_r, _ = cam.resized(32, 30).project(pts)
    torch.testing.assert_close(uv_r, (uv + 0.5) * 0.5 - 0.5)
    uv_c, _ = cam.cropped(4, 5, 40, 40).project(pts)
    torch.testing.assert_close(uv_c, uv - torch.tensor([4.0, 5.0], dtype=torch.float64))
    uv_n, _ = cam.normalized().project(pts)
    torch.testing.assert_close(uv_n, uv / torch.tensor([64.0, 60.0], dtype=torch.float64))
    back = cam.normalized().scaled(64, 60)
    assert (back.width, back.height) == (64, 60)
    torch.testing.assert_close(back.fx, cam.fx)


def test_unproject_depth_kinds():
    cam = make()
    pts = torch.tensor([[0.1, -0.2, 1.0], [0.3, 0.1, 2.0]], dtype=torch.float64)
    uv, _ = cam.project(pts)
    p_range, ok = cam.unproject_depth(uv, pts.norm(dim=-1), kind="range")
    torch.testing.assert_close(p_range, pts)
    p_z, ok_z = cam.unproject_depth(uv, pts[:, 2], kind="z")
    torch.testing.assert_close(p_z, pts)
    assert ok.all() and ok_z.all()
    with pytest.raises(ValueError, match="kind"):
        cam.unproject_depth(uv, pts[:, 2], kind="depth")


def test_bad_input_is_named():
    cam = make()
    with pytest.raises(ValueError, match=r"points: expected shape \(\.\.\., \*, 3\)"):
        cam.project(torch.zeros(4, 2))
    with pytest.raises(TypeError, match="points"):
        cam.project(torch.zeros(4, 3, dtype=torch.int64))
    with pytest.raises(ValueError, match="width"):
        Pinhole(fx=1.0, fy=1.0, cx=0.0, cy=0.0, width=0, height=3)
    with pytest.raises(ValueError, match="broadcast"):
        Pinhole(fx=torch.ones(2), fy=torch.ones(3), cx=0.0, cy=0.0, width=3, height=3)
    with pytest.raises(TypeError):
        CameraModel()  # abstract


def test_points_behind_are_invalid_and_finite():
    cam = make()
    uv, valid = cam.project(torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0]], dtype=torch.float64))
    assert not valid.any() and torch.isfinite(uv).all()
