"""Scaramuzza OCamCalib model in the SceneEgo/EgoWholeBody/UnrealEgo convention."""

import functools
import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom.cameras import OCam, camera_from_dict

F64 = torch.float64
P = np.polynomial.polynomial


def lens(phi):
    """An equidistant-like 1024 x 1024 fisheye: rho = 512 px at 95 degrees (~190 degree circle)."""
    k = -0.02
    f = 512 / (math.radians(95) * (1 + k * math.radians(95) ** 2))
    return f * phi * (1 + k * phi**2)


@functools.cache
def fitted_polynomials(through_origin=False, deg_w2c=12, deg_c2w=5):
    """W2C and C2W fitted separately with numpy.polyfit, as the OCamCalib toolbox does."""
    phi = np.linspace(0, math.radians(100), 2000)
    rho = lens(phi)
    elevation = phi - math.pi / 2
    if through_origin:  # rho(-pi/2) = 0 exactly: fit in phi without constant term, then shift
        coef_phi = np.linalg.lstsq(
            np.stack([phi**i for i in range(1, deg_w2c + 1)], 1), rho, rcond=None
        )[0]
        w2c = (np.polynomial.Polynomial(np.r_[0.0, coef_phi]))(
            np.polynomial.Polynomial([math.pi / 2, 1.0])
        ).coef
    else:
        w2c = np.polyfit(elevation, rho, deg_w2c)[::-1].copy()
    f0 = lens(1e-8) / 1e-8
    z = np.where(
        phi > 0, -rho / np.tan(np.maximum(phi, 1e-12)), -f0
    )  # ray (q, -C2W(rho)) at angle phi
    c2w = np.polyfit(rho, z, deg_c2w)[::-1].copy()
    return w2c, c2w


def make_ocam(affine=(1.0, 0.0, 0.0), centre=(511.3, 509.8), through_origin=False, dtype=F64):
    w2c, c2w = fitted_polynomials(through_origin)
    c, d, e = affine
    return OCam(
        xc=torch.tensor(centre[0], dtype=dtype), yc=centre[1], c=c, d=d, e=e,
        poly_c2w=torch.tensor(c2w, dtype=dtype), poly_w2c=torch.tensor(w2c, dtype=dtype),
        radius=512.0, width=1024, height=1024,
    )  # fmt: skip


AFFINE = (1.0008, 2.1e-4, -3.5e-4)
CAM = make_ocam(AFFINE)  # shared by the property tests (cameras are immutable)
CAM_RESIDUAL = CAM.round_trip_residual()


def ref_world2cam(points, cam):
    """The datasets' world2camera in numpy (theta = atan(-z / |xy|)), plus the affine term."""
    p = np.asarray(points, dtype=np.float64)
    norm = np.linalg.norm(p[:, :2], axis=1)
    theta = np.arctan(-p[:, 2] / norm)
    rho = P.polyval(theta, cam.poly_w2c.numpy())
    x, y = p[:, 0] / norm * rho, p[:, 1] / norm * rho
    c, d, e = float(cam.c), float(cam.d), float(cam.e)
    return np.stack([c * x + d * y + float(cam.xc), e * x + y + float(cam.yc)], 1)


def ref_cam2world(uv, cam):
    """The datasets' camera2world ray: (A^-1 (p - centre), -C2W(rho)), normalised."""
    uv = np.asarray(uv, dtype=np.float64)
    A = np.array([[float(cam.c), float(cam.d)], [float(cam.e), 1.0]])
    q = np.linalg.solve(A, (uv - [float(cam.xc), float(cam.yc)]).T).T
    rho = np.linalg.norm(q, axis=1)
    ray = np.concatenate([q, -P.polyval(rho, cam.poly_c2w.numpy())[:, None]], 1)
    return ray / np.linalg.norm(ray, axis=1, keepdims=True)


def rays_at(theta, phi):
    return torch.stack(
        [torch.sin(theta) * torch.cos(phi), torch.sin(theta) * torch.sin(phi), torch.cos(theta)], -1
    )


def angle(a, b):
    return torch.atan2(torch.linalg.cross(a, b).norm(dim=-1), (a * b).sum(-1))


# ------------------------------------------------------------------ conventions
def test_axis_maps_to_centre_and_axes_to_image_directions():
    cam = make_ocam()
    pts = torch.tensor(
        [[0.0, 0.0, 2.0], [0.3, 0.0, 1.0], [0.0, 0.3, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]],
        dtype=F64,
    )
    uv, valid = cam.project(pts)
    torch.testing.assert_close(uv[0], torch.tensor([511.3, 509.8], dtype=F64))
    assert uv[1, 0] > 511.3 and abs(uv[1, 1] - 509.8) < 1e-9  # x right = column
    assert uv[2, 1] > 509.8 and abs(uv[2, 0] - 511.3) < 1e-9  # y down = row
    assert (
        valid[:4].all() and not valid[4]
    )  # 90 degrees is inside the ~190 degree FOV, behind is not
    assert math.degrees(float(cam.theta_max)) == pytest.approx(95.0, abs=0.05)
    assert float(cam.fov) > math.radians(189)
    rays, ok = cam.unproject(torch.tensor([[511.3, 509.8]], dtype=F64))
    torch.testing.assert_close(rays[0], torch.tensor([0.0, 0.0, 1.0], dtype=F64))


@pytest.mark.parametrize("affine", [(1.0, 0.0, 0.0), AFFINE])
def test_matches_the_dataset_formulas(affine):
    cam = make_ocam(affine)
    torch.manual_seed(1)
    theta = torch.rand(200, dtype=F64) * math.radians(94) + 1e-3
    pts = rays_at(theta, torch.rand(200, dtype=F64) * 2 * math.pi) * 3.0
    uv, valid = cam.project(pts)
    assert valid.all()
    np.testing.assert_allclose(uv.numpy(), ref_world2cam(pts.numpy(), cam), rtol=0, atol=1e-9)
    pix = torch.rand(200, 2, dtype=F64) * 700 + 160
    rays, _ = cam.unproject(pix)
    np.testing.assert_allclose(rays.numpy(), ref_cam2world(pix.numpy(), cam), rtol=0, atol=1e-12)


def test_affine_term_is_applied():
    plain, stretched = make_ocam(), make_ocam(AFFINE)
    p = torch.tensor([[0.8, 0.5, 0.4]], dtype=F64)
    assert (plain.project(p)[0] - stretched.project(p)[0]).norm() > 0.1


# ------------------------------------------------------------------ round trips
def test_round_trip_residual_is_reported_and_small_for_a_consistent_calibration():
    cam = make_ocam(AFFINE)
    res = float(cam.round_trip_residual())
    assert 1e-7 < res < math.radians(0.05)  # not exact (two separate fits), but well below 0.05 deg
    # A calibration whose W2C disagrees with its C2W (3 % scale) is reported as such.
    bad = cam.replace(poly_w2c=cam.poly_w2c * 1.03)
    assert float(bad.round_trip_residual()) > 10 * res
    # Batched cameras report one residual each.
    both = OCam.stack([cam, bad])
    torch.testing.assert_close(
        both.round_trip_residual(),
        torch.stack([cam.round_trip_residual(), bad.round_trip_residual()]),
    )


@given(
    st.lists(
        st.tuples(st.floats(0.0, 0.995), st.floats(0, 2 * math.pi), st.floats(0.01, 100.0)),
        min_size=1,
        max_size=10,
    )
)
def test_project_then_unproject_within_the_reported_residual(samples):
    cam = CAM
    s = torch.tensor(samples, dtype=F64)
    rays = rays_at(s[:, 0] * cam.theta_max, s[:, 1])
    uv, valid = cam.project(rays * s[:, 2:])
    assert valid.all()
    back, ok = cam.unproject(uv)
    inside = ok  # the rim may reproject a hair outside the image circle
    assert inside[s[:, 0] < 0.98].all()
    # the residual is the max over a dense grid of the image circle: allow 2 % for in-between rays
    assert angle(back[inside], rays[inside]).max() <= 1.02 * CAM_RESIDUAL


@given(st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(0, 2 * math.pi)), min_size=1, max_size=10))
def test_unproject_then_project_within_the_reported_residual(samples):
    cam = CAM
    s = torch.tensor(samples, dtype=F64)
    q = s[:, :1] * 511.0 * torch.stack([torch.cos(s[:, 1]), torch.sin(s[:, 1])], -1)
    A = torch.tensor([[cam.c, cam.d], [cam.e, 1.0]], dtype=F64)
    uv = q @ A.T + torch.stack([cam.xc, cam.yc])
    rays, ok = cam.unproject(uv)
    assert ok.all()
    uv2, ok2 = cam.project(rays)
    assert ok2.all()
    back, _ = cam.unproject(uv2)
    assert angle(back, rays).max() <= 1.02 * CAM_RESIDUAL
    # in pixels: the residual angle times the local scale (<= ~330 px/rad here)
    assert (uv2 - uv).norm(dim=-1).max() <= 400 * CAM_RESIDUAL + 1e-9


def test_validity_outside_image_circle_and_fov():
    cam = make_ocam()
    uv = torch.tensor(
        [[511.3 + 511.0, 509.8], [511.3 + 513.0, 509.8], [-3000.0, 4000.0]], dtype=F64
    )
    rays, ok = cam.unproject(uv)
    assert ok.tolist() == [True, False, False] and torch.isfinite(rays).all()
    t = torch.tensor([float(cam.theta_max) - 1e-6, float(cam.theta_max) + 1e-6, math.pi], dtype=F64)
    uv, valid = cam.project(rays_at(t, torch.zeros_like(t)))
    assert valid.tolist() == [True, False, False] and torch.isfinite(uv).all()


# ------------------------------------------------------------------ gradients
NAMES = ["xc", "yc", "c", "d", "e", "poly_c2w", "poly_w2c", "radius"]


def _leaves(cam):
    return tuple(getattr(cam, n).detach().clone().requires_grad_(True) for n in NAMES)


def test_gradcheck_project_unproject_depth():
    cam = make_ocam(AFFINE, through_origin=True)
    vals = _leaves(cam)
    scales = {n: getattr(cam, n).detach() for n in ("poly_c2w", "poly_w2c")}

    def build(v):
        # Polynomial leaves are relative multipliers: a 1e-6 step on the raw rho^5 coefficient would
        # move the rim by hundreds of pixels: finite differences need the coefficients' own scale.
        kw = dict(zip(NAMES, v, strict=True))
        kw.update({n: kw[n] * scales[n] for n in scales})
        return OCam(**kw, width=1024, height=1024)

    vals = tuple(torch.ones_like(v) if n in scales else v for n, v in zip(NAMES, vals, strict=True))
    for v in vals:
        v.requires_grad_(True)
    # includes the optical axis (r = 0) and a point past 90 degrees
    pts = torch.tensor(
        [[0.0, 0.0, 1.0], [0.2, -0.1, 1.0], [1.0, 0.5, -0.05], [1e-9, 2e-9, 1.0]],
        dtype=F64,
        requires_grad=True,
    )
    uv = torch.tensor(
        [[511.3, 509.8], [700.0, 300.0], [100.0, 800.0]], dtype=F64, requires_grad=True
    )
    depth = torch.tensor([1.0, 2.0, 0.5], dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda p, *v: build(v).project(p)[0], (pts, *vals))
    assert torch.autograd.gradcheck(lambda q, *v: build(v).unproject(q)[0], (uv[1:], *vals))
    assert torch.autograd.gradcheck(
        lambda q, dep, *v: build(v).unproject_depth(q, dep)[0], (uv[1:], depth[1:], *vals)
    )


def test_no_nan_in_values_or_gradients_at_singular_points():
    cam = make_ocam(AFFINE)
    vals = _leaves(cam)
    c = OCam(**dict(zip(NAMES, vals, strict=True)), width=1024, height=1024)
    tmax = float(c.theta_max.detach())
    pts = torch.tensor(
        [
            [0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, -1.0],
            [math.sin(tmax), 0.0, math.cos(tmax)],
            [1e-300, 0.0, 1.0],
        ],
        dtype=F64, requires_grad=True,
    )  # fmt: skip
    uv, valid = c.project(pts)
    assert valid.tolist() == [True, False, False, True, True]
    pix = torch.tensor(
        [[511.3, 509.8], [511.3 + 512.0, 509.8], [1e5, 1e5]], dtype=F64, requires_grad=True
    )
    rays, ok = c.unproject(pix)
    loss = uv.sum() + rays.sum() + c.round_trip_residual() + c.theta_max
    grads = torch.autograd.grad(loss, [pts, pix, *vals])
    assert all(torch.isfinite(g).all() for g in grads)
    assert torch.isfinite(uv).all() and torch.isfinite(rays).all()


# ------------------------------------------------------------------ interface
def test_batched_float32_dict_and_intrinsics_ops():
    cam = make_ocam(AFFINE)
    other = make_ocam((0.999, 0.0, 1e-4), centre=(500.0, 520.0))
    batch = OCam.stack([cam, other])
    pts = torch.tensor(
        [[[0.3, -0.2, 1.0], [1.0, 0.4, 0.05]], [[0.0, 0.1, 1.0], [-0.5, 0.5, 0.5]]], dtype=F64
    )
    uv, _ = batch.project(pts)
    torch.testing.assert_close(uv[1], other.project(pts[1])[0])
    rays, _ = batch.unproject(uv)
    torch.testing.assert_close(rays[0], cam.unproject(uv[0])[0])
    # float32
    uv32, ok32 = cam.to(torch.float32).project(pts[0].float())
    torch.testing.assert_close(uv32.double(), cam.project(pts[0])[0], rtol=0, atol=5e-3)
    # dict round trip via the registry
    back = camera_from_dict(cam.to_dict())
    assert isinstance(back, OCam) and back.dtype == cam.dtype
    torch.testing.assert_close(back.project(pts[0])[0], cam.project(pts[0])[0], rtol=0, atol=1e-12)
    # resized / cropped / normalized act on pixels exactly, in both directions
    p = pts[0]
    u0, _ = cam.project(p)
    torch.testing.assert_close(
        cam.resized(256, 512).project(p)[0], (u0 + 0.5) * torch.tensor([0.25, 0.5], dtype=F64) - 0.5
    )
    torch.testing.assert_close(
        cam.cropped(100, 50, 800, 900).project(p)[0], u0 - torch.tensor([100.0, 50.0], dtype=F64)
    )
    torch.testing.assert_close(cam.normalized().project(p)[0], u0 / 1024)
    small = cam.resized(256, 512)
    r_small, _ = small.unproject((u0 + 0.5) * torch.tensor([0.25, 0.5], dtype=F64) - 0.5)
    torch.testing.assert_close(r_small, cam.unproject(u0)[0])
    assert float(small.theta_max) == pytest.approx(float(cam.theta_max))


# ------------------------------------------------------------------ JSON
def test_from_json_sceneego_form_and_to_json(tmp_path):
    cam = make_ocam(AFFINE)
    data = {
        "name": "fisheye",
        "size": [1024, 1024],
        "intrinsic": [
            [1.0, 0.0, 511.3, 0.0],
            [0.0, 1.0, 509.8, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        "imageCircleRadius": 512,
        "polynomialC2W": cam.poly_c2w.tolist(),
        "polynomialW2C": cam.poly_w2c.tolist(),
        "affine": list(AFFINE),
    }
    path = tmp_path / "fisheye.calibration.json"
    path.write_text(json.dumps(data))
    loaded = OCam.from_json(path, dtype=F64)
    pts = torch.tensor([[0.3, -0.2, 1.0], [1.0, 0.4, 0.05]], dtype=F64)
    torch.testing.assert_close(loaded.project(pts)[0], cam.project(pts)[0])
    assert (loaded.width, loaded.height) == (1024, 1024)
    out = tmp_path / "out.json"
    written = loaded.to_json(out)
    assert json.loads(out.read_text()) == written
    again = OCam.from_json(out, dtype=F64)
    for n in NAMES:
        torch.testing.assert_close(getattr(again, n), getattr(cam, n))


def test_from_json_unrealego_form_and_non_square_size(tmp_path):
    cam = make_ocam()
    data = {
        "name": "unreal_ego_pose", "size": [1280, 1024], "image_center": [600.5, 509.8],
        "imageCircleRadius": 512.0, "polynomialC2W": cam.poly_c2w.tolist(),
        "polynomialW2C": cam.poly_w2c.tolist(), "affine": [1.0, 0.0, 0.0],
    }  # fmt: skip
    loaded = OCam.from_json(data, dtype=F64)
    assert (loaded.width, loaded.height) == (1280, 1024)
    torch.testing.assert_close(
        loaded.project(torch.tensor([[0.0, 0.0, 1.0]], dtype=F64))[0][0],
        torch.tensor([600.5, 509.8], dtype=F64),
    )
    del data["affine"]  # the datasets' code ignores the affine term: missing means identity
    assert float(OCam.from_json(data).c) == 1.0


def test_bad_json_and_params_are_named(tmp_path):
    cam = make_ocam()
    base = {"size": [1024, 1024], "image_center": [512, 512], "imageCircleRadius": 512,
            "polynomialC2W": cam.poly_c2w.tolist(),
            "polynomialW2C": cam.poly_w2c.tolist()}  # fmt: skip
    with pytest.raises(ValueError, match="imageCircleRadius"):
        OCam.from_json({k: v for k, v in base.items() if k != "imageCircleRadius"})
    with pytest.raises(ValueError, match="intrinsic"):
        OCam.from_json({k: v for k, v in base.items() if k != "image_center"})
    with pytest.raises(ValueError, match="affine"):
        OCam.from_json({**base, "affine": [1.0, 0.0]})
    bad = tmp_path / "broken.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="broken.json"):
        OCam.from_json(bad)
    with pytest.raises(ValueError, match="a0 must be negative"):
        cam.replace(poly_c2w=-cam.poly_c2w)
    with pytest.raises(ValueError, match="determinant"):
        cam.replace(c=torch.tensor(0.0, dtype=F64))
    with pytest.raises(ValueError, match="radius"):
        cam.replace(radius=torch.tensor(-1.0, dtype=F64))
    with pytest.raises(ValueError, match="single camera"):
        OCam.stack([cam, cam]).to_json()


def test_kernels_trace_without_graph_breaks():
    """No host syncs or data-dependent Python control flow in the kernels (torch.compile)."""
    pts = torch.tensor(
        [[0.1, -0.2, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, -0.5]], dtype=F64
    )
    uv = torch.tensor([[511.3, 509.8], [100.0, 400.0], [9000.0, 0.0]], dtype=F64)
    proj = torch.compile(CAM._project, backend="eager", fullgraph=True)
    unproj = torch.compile(CAM._unproject, backend="eager", fullgraph=True)
    torch.testing.assert_close(proj(pts)[0], CAM.project(pts)[0])
    torch.testing.assert_close(unproj(uv)[0], CAM.unproject(uv)[0])
