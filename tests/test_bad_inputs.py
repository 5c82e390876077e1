"""Non-finite inputs at the camera boundary: valid=False, finite placeholders, zero gradients."""

from __future__ import annotations

import pytest
import torch

from egogeom.cameras import (
    EUCM,
    UCM,
    DoubleSphere,
    Fisheye624,
    KannalaBrandt,
    OCam,
    Pinhole,
)

F64 = torch.float64
NAN, INF = float("nan"), float("inf")


NAMES = ["kb", "pinhole", "ds", "ucm", "eucm", "f624", "ocam"]


def make(name):
    """A camera of model ``name`` and the leaf tensors its parameters were built from."""
    t = lambda *v: [torch.tensor(x, dtype=F64, requires_grad=True) for x in v]  # noqa: E731
    fx, fy, cx, cy, xi, alpha, beta = t(80.0, 81.0, 63.5, 63.0, -0.1, 0.6, 1.1)
    (k,) = t([0.02, -0.004, 0.0, 0.0])
    W = H = 128
    if name == "kb":
        zero = torch.zeros((), dtype=F64)
        return KannalaBrandt(fx=fx, fy=fy, cx=cx, cy=cy, k=k, skew=zero, width=W, height=H), [fx, k]
    if name == "pinhole":
        return Pinhole(fx, fy, cx, cy, width=W, height=H), [fx, cy]
    if name == "ds":
        return DoubleSphere(fx, fy, cx, cy, xi=xi, alpha=alpha, width=W, height=H), [fx, xi, alpha]
    if name == "ucm":
        return UCM(fx, fy, cx, cy, alpha=alpha, width=W, height=H), [fx, alpha]
    if name == "eucm":
        cam = EUCM(fx, fy, cx, cy, alpha=alpha, beta=beta, width=W, height=H)
        return cam, [fx, alpha, beta]
    if name == "f624":
        k6, p, s = t([0.02, -0.004, 0, 0, 0, 0], [1e-4, 0.0], [0.0] * 4)
        cam = Fisheye624(fx=fx, fy=fy, cx=cx, cy=cy, k=k6, p=p, s=s, width=W, height=H)
        return cam, [fx, k6, p, s]
    xc, yc, c, d, e, a, b, r = t(
        63.5, 63.0, 1.0, 0.0, 0.0, [-50.0, 0.0, 1e-3], [40.0, 30.0, 2.0], 64.0
    )
    cam = OCam(xc=xc, yc=yc, c=c, d=d, e=e, poly_c2w=a, poly_w2c=b, radius=r, width=W, height=H)
    return cam, [xc, a, b]


def _finite_grads(leaves):
    """A masked-out NaN leaves no NaN in any parameter's gradient (OCam's two polynomials each
    serve one direction, so not every leaf gets one)."""
    grads = [t.grad for t in leaves if t.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


BAD_POINTS = [(NAN, 0.0, 1.0), (INF, 0.0, 1.0), (0.0, -INF, 1.0), (0.1, 0.1, NAN), (INF, INF, INF)]
BAD_PIXELS = [(NAN, 10.0), (10.0, INF), (-INF, -INF), (NAN, NAN)]


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_points_are_invalid_with_zero_gradients(name):
    cam, leaves = make(name)
    good = [(0.1, 0.2, 1.0), (0.3, -0.1, 0.8)]
    pts = torch.tensor(good + BAD_POINTS, dtype=F64, requires_grad=True)
    uv, valid = cam.project(pts)
    assert valid.tolist() == [True, True] + [False] * len(BAD_POINTS)
    assert torch.isfinite(uv).all() and (uv[2:] == 0).all()
    uv[valid].sum().backward()
    assert torch.isfinite(pts.grad).all() and (pts.grad[2:] == 0).all()
    _finite_grads(leaves)


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_pixels_are_invalid_with_zero_gradients(name):
    cam, leaves = make(name)
    uv = torch.tensor([(60.0, 61.0), *BAD_PIXELS], dtype=F64, requires_grad=True)
    rays, valid = cam.unproject(uv)
    assert valid.tolist() == [True] + [False] * len(BAD_PIXELS)
    assert torch.equal(rays[1:], torch.tensor([[0.0, 0.0, 1.0]] * len(BAD_PIXELS), dtype=F64))
    rays[valid].sum().backward()
    assert torch.isfinite(uv.grad).all() and (uv.grad[1:] == 0).all()
    _finite_grads(leaves)


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_kannala_brandt_nan_pixel_no_longer_crashes_and_inf_depth_is_invalid(dtype):
    K = torch.tensor([[80.0, 0, 63.5], [0, 80.0, 63.5], [0, 0, 1]], dtype=dtype)
    kb = KannalaBrandt.from_K_d(K, torch.tensor([0.02, -0.004, 0.0, 0.0], dtype=dtype), 128, 128)
    rays, valid = kb.unproject(torch.tensor([[NAN, 10.0]], dtype=dtype))
    assert not valid.any() and torch.isfinite(rays).all()
    depth = torch.tensor([INF, NAN, 2.0], dtype=dtype, requires_grad=True)
    pts, ok = kb.unproject_depth(torch.tensor([[60.0, 60.0]] * 3, dtype=dtype), depth)
    assert ok.tolist() == [False, False, True] and torch.isfinite(pts).all()
    pts[ok].sum().backward()
    assert torch.isfinite(depth.grad).all() and (depth.grad[:2] == 0).all()
    assert abs(float(pts[2].detach().norm()) - 2.0) < 1e-5


def test_metrics_refuse_empty_input_and_non_finite_scalars():
    from egogeom import metrics

    empty_t = torch.zeros(0, 15, 3)
    empty_j = torch.zeros(4, 0, 3)
    for fn in (metrics.mpjpe, metrics.pa_mpjpe, metrics.pck):
        for e in (empty_t, empty_j):
            with pytest.raises(ValueError, match="empty"):
                fn(e, e)
    with pytest.raises(ValueError, match="empty"):
        metrics.npp(empty_t)
    g = torch.randn(8, 15, 3)
    for bad in (NAN, INF):
        with pytest.raises(ValueError, match="floor_height: expected a finite number"):
            metrics.npp(g, floor_height=bad)
        with pytest.raises(ValueError, match="floor_height"):
            metrics.mpe(g, floor_height=bad)
    with pytest.raises(TypeError, match="fps: expected a real number, got NoneType"):
        metrics.jerk(g, fps=None)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fps"):
        metrics.jerk(g, fps=-30.0)
