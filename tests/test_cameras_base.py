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


def test_indexing_with_ellipsis_keeps_vector_params():
    from egogeom.cameras import KannalaBrandt

    k = torch.arange(24, dtype=torch.float64).reshape(2, 3, 4) * 1e-3
    cams = KannalaBrandt(fx=100.0, fy=100.0, cx=32.0, cy=32.0, k=k, skew=0.0, width=64, height=64)
    sub = cams[..., 1]
    assert sub.batch_shape == (2,) and sub.k.shape == (2, 4)
    torch.testing.assert_close(sub.k, k[:, 1])
    torch.testing.assert_close(cams[1].k, k[1])
    torch.testing.assert_close(cams[:, 2].k, k[:, 2])
    with pytest.raises(IndexError):
        cams.stack([cams, cams], dim=5)


def test_depth_shape_must_match_the_point_axis():
    cams = make((3,))
    uv = torch.full((3, 3, 2), 30.0, dtype=torch.float64)
    with pytest.raises(ValueError, match="depth"):
        cams.unproject_depth(uv, torch.ones(3, 3, 1, dtype=torch.float64))
    pts, _ = cams.unproject_depth(uv, torch.ones(3, dtype=torch.float64))  # last dim = point axis N
    assert pts.shape == (3, 3, 3)


def test_dtype_survives_dict_and_numpy():
    import numpy as np

    cam = make()
    assert camera_from_dict(cam.to_dict()).dtype == torch.float64
    cam_np = Pinhole(fx=np.float64(100.0) * np.ones(2), fy=100.0, cx=1.0, cy=1.0, width=4, height=4)
    assert cam_np.dtype == torch.float64


def test_batch_ops_carry_derived_caches_equal_to_recomputed():
    """Indexing/stacking/unsqueeze/to skip re-validation: their caches must equal fresh ones."""
    from egogeom.cameras import KannalaBrandt

    k = torch.tensor([[0.01, -0.002, 0.0, 0.0], [0.05, -0.01, 0.001, 0.0]], dtype=torch.float64)
    cams = KannalaBrandt(fx=80.0, fy=81.0, cx=63.5, cy=62.0, k=k, skew=0.0, width=128, height=128)
    fresh = KannalaBrandt(
        fx=80.0, fy=81.0, cx=63.5, cy=62.0, k=k[1], skew=0.0, width=128, height=128
    )
    variants = {
        "index": cams[1],
        "ellipsis": cams[..., 1],
        "stack": KannalaBrandt.stack([cams[0], cams[1]], 0)[1],
        "unsqueeze": cams.unsqueeze(0)[0, 1],
    }
    for name, cam in variants.items():
        for attr in KannalaBrandt.derived:
            torch.testing.assert_close(getattr(cam, attr), getattr(fresh, attr), msg=name)
    cast = cams.to(torch.float32)
    assert cast._table.dtype == torch.float32 and cast.theta_max.dtype == torch.float32
    with pytest.raises(ValueError, match="dtype"):
        KannalaBrandt.stack([cams[0], cast[1]])


def test_map_tensors_applies_to_parameters_and_derived_tensors():
    from egogeom.cameras import KannalaBrandt

    kb = KannalaBrandt.from_K_d(
        torch.tensor([[60.0, 0, 64], [0, 60, 64], [0, 0, 1]], dtype=torch.float64),
        torch.tensor([0.02, -0.004, 0.0, 0.0], dtype=torch.float64),
        128,
        128,
    )
    half = kb.map_tensors(lambda t: t.to(torch.float32))
    assert half.dtype == torch.float32 and type(half) is KannalaBrandt
    for n, t in half.params().items():
        assert t.dtype == torch.float32, n
    for n in half.derived:
        assert getattr(half, n).dtype == torch.float32, n
    pts = torch.tensor([[0.3, -0.2, 1.0], [1.0, 0.0, -0.1]], dtype=torch.float64)
    torch.testing.assert_close(half.project(pts.float())[0], kb.project(pts)[0].float())
