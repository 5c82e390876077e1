"""2.5D heatmaps + depth maps -> 3D joints (egogeom.keypoints)."""

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from kornia.geometry.subpix import spatial_expectation2d, spatial_softmax2d

from egogeom.cameras import KannalaBrandt, Pinhole
from egogeom.keypoints import (
    Keypoints25D,
    LearnableSoftArgmax,
    Unproject25D,
    cells_to_pixels,
    integrate_depth,
    pixels_to_cells,
    soft_argmax,
    unproject_25d,
    unproject_cells,
)

F64 = torch.float64


def grid(h, w, dtype=F64):
    """(h, w) column and row index maps."""
    rows, cols = torch.meshgrid(
        torch.arange(h, dtype=dtype), torch.arange(w, dtype=dtype), indexing="ij"
    )
    return cols, rows


def bilinear_logits(cells, h, w):
    """Logits whose softmax puts bilinear weights on the 4 cells around ``cells (..., 2)``.

    The mean of those weights is exactly ``cells``, so soft-argmax must return it exactly.
    """
    x0 = cells[..., 0].floor().clamp(0, w - 2)
    y0 = cells[..., 1].floor().clamp(0, h - 2)
    fx, fy = cells[..., 0] - x0, cells[..., 1] - y0
    cols, rows = grid(h, w, cells.dtype)
    wx = torch.where(cols == x0[..., None, None], 1 - fx[..., None, None], 0.0) + torch.where(
        cols == x0[..., None, None] + 1, fx[..., None, None], 0.0
    )
    wy = torch.where(rows == y0[..., None, None], 1 - fy[..., None, None], 0.0) + torch.where(
        rows == y0[..., None, None] + 1, fy[..., None, None], 0.0
    )
    return (wx * wy).log().clamp_min(-1e4)  # exp(-1e4) is exactly 0 in float32/64


def pinhole(batch=(), dtype=F64, size=256):
    f = torch.full(batch, 100.0, dtype=dtype)
    return Pinhole(
        fx=f, fy=f * 1.05, cx=(size - 1) / 2, cy=(size - 1) / 2 + 3.0, width=size, height=size
    )


# ---------------------------------------------------------------------------------- soft-argmax
def test_shapes_and_beta_broadcasting():
    H = torch.randn(2, 5, 3, 6, 7)
    coords, probs = soft_argmax(H)
    assert coords.shape == (2, 5, 3, 2) and probs.shape == H.shape
    torch.testing.assert_close(probs.sum((-2, -1)), torch.ones(2, 5, 3))
    beta = torch.tensor([0.5, 1.0, 4.0])
    c_j, _ = soft_argmax(H, beta)
    for j in range(3):
        torch.testing.assert_close(
            c_j[..., j, :], soft_argmax(H[..., j : j + 1, :, :], float(beta[j]))[0][..., 0, :]
        )
    c_b, _ = soft_argmax(H, beta.expand(2, 5, 3))  # per-sample temperatures broadcast too
    torch.testing.assert_close(c_b, c_j)
    assert soft_argmax(H.double())[0].dtype == F64


@given(h=st.integers(2, 12), w=st.integers(2, 12), data=st.data())
def test_peaked_heatmap_gives_the_cell(h, w, data):
    i, j = data.draw(st.integers(0, h - 1)), data.draw(st.integers(0, w - 1))
    H = torch.zeros(1, h, w, dtype=F64)
    H[0, i, j] = 1e4
    coords, probs = soft_argmax(H)
    assert coords[0].tolist() == [float(j), float(i)]
    assert probs[0, i, j] == 1.0


@given(
    cx=st.floats(14.0, 25.0),
    cy=st.floats(14.0, 21.0),
    sigma=st.floats(1.0, 2.0),
)
def test_gaussian_heatmap_gives_its_subcell_centre(cx, cy, sigma):
    # softmax(beta * H) with H = -r^2/2 and beta = 1/sigma^2 is a Gaussian of std sigma; away from
    # the borders (>= 7 sigma) its discrete mean is its centre to ~1e-9 cells.
    cols, rows = grid(36, 40)
    H = (-0.5 * ((cols - cx) ** 2 + (rows - cy) ** 2))[None]
    coords, _ = soft_argmax(H, 1.0 / sigma**2)
    torch.testing.assert_close(coords[0], torch.tensor([cx, cy], dtype=F64), atol=1e-7, rtol=0)


@given(seed=st.integers(0, 2**31 - 1), beta=st.floats(0.05, 20.0))
def test_matches_kornia_spatial_softmax(seed, beta):
    # kornia divides by a temperature: its temperature is 1 / beta.
    H = torch.randn(2, 3, 5, 7, dtype=F64, generator=torch.Generator().manual_seed(seed))
    coords, probs = soft_argmax(H, beta)
    ref = spatial_softmax2d(H, torch.tensor(1.0 / beta, dtype=F64))
    torch.testing.assert_close(probs, ref)
    torch.testing.assert_close(coords, spatial_expectation2d(ref, normalized_coordinates=False))


@given(seed=st.integers(0, 2**31 - 1), b1=st.floats(0.01, 10.0), ratio=st.floats(1.0, 10.0))
def test_larger_beta_is_sharper(seed, b1, ratio):
    H = torch.randn(4, 6, 6, dtype=F64, generator=torch.Generator().manual_seed(seed))
    _, p1 = soft_argmax(H, b1)
    _, p2 = soft_argmax(H, b1 * ratio)
    entropy = lambda p: -(p * p.clamp_min(1e-300).log()).sum((-2, -1))  # noqa: E731
    assert (entropy(p2) <= entropy(p1) + 1e-12).all()
    assert (p2.amax((-2, -1)) >= p1.amax((-2, -1)) - 1e-12).all()
    if ratio > 1.5:  # a random map has distinct logits: strictly sharper
        assert (entropy(p2) < entropy(p1)).all()


@given(seed=st.integers(0, 2**31 - 1), shift=st.floats(-1e3, 1e3))
def test_shift_invariance(seed, shift):
    H = torch.randn(3, 4, 5, dtype=F64, generator=torch.Generator().manual_seed(seed))
    c1, p1 = soft_argmax(H, 2.0)
    c2, p2 = soft_argmax(H + shift, 2.0)
    torch.testing.assert_close(p1, p2)
    torch.testing.assert_close(c1, c2)


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_huge_logits_stay_finite(dtype):
    big = torch.finfo(dtype).max
    H = torch.tensor([[[0.3 * big, -big], [0.0, big]], [[1e30, 1e30], [-1e30, 0.0]]], dtype=dtype)
    H.requires_grad_(True)
    beta = torch.tensor([1e3, 5.0], dtype=dtype, requires_grad=True)  # beta * H overflows naively
    coords, probs = soft_argmax(H, beta)
    assert torch.isfinite(coords).all() and torch.isfinite(probs).all()
    torch.testing.assert_close(
        coords[0], torch.tensor([1.0, 1.0], dtype=dtype)
    )  # all mass on the max
    torch.testing.assert_close(
        coords[1], torch.tensor([0.5, 0.0], dtype=dtype)
    )  # a tie: split evenly
    (coords.sum() + probs[..., 0, 0].sum()).backward()
    assert torch.isfinite(H.grad).all() and torch.isfinite(beta.grad).all()
    # zero and negative temperatures: uniform, and mass on the minimum
    assert torch.isfinite(soft_argmax(H.detach(), 0.0)[0]).all()
    torch.testing.assert_close(
        soft_argmax(H.detach()[:1], -1e3)[0][0], torch.tensor([1.0, 0.0], dtype=dtype)
    )


def test_soft_argmax_gradcheck():
    H = torch.randn(2, 3, 4, dtype=F64, requires_grad=True)
    beta = torch.tensor([0.7, 2.0], dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda h, b: soft_argmax(h, b), (H, beta))
    assert torch.autograd.gradgradcheck(lambda h, b: soft_argmax(h, b)[0], (H, beta))


# ---------------------------------------------------------------------------- cells <-> pixels
def test_cell_centre_convention():
    cells = torch.tensor([[0.0, 0.0], [15.0, 15.0], [-0.5, -0.5], [15.5, 15.5]], dtype=F64)
    uv = cells_to_pixels(cells, (16, 16), (256, 256))
    # cell 0 covers pixels 0..15 (centres), mean 7.5; the cell grid's edges are the image's.
    torch.testing.assert_close(
        uv, torch.tensor([[7.5, 7.5], [247.5, 247.5], [-0.5, -0.5], [255.5, 255.5]], dtype=F64)
    )
    torch.testing.assert_close(
        pixels_to_cells(torch.tensor([[7.5, 7.5]], dtype=F64), (16, 16), (256, 256)), cells[:1]
    )
    # non-square, x = column uses widths, y = row uses heights
    uv = cells_to_pixels(torch.tensor([0.0, 0.0], dtype=F64), (8, 4), (64, 48))
    torch.testing.assert_close(uv, torch.tensor([3.5, 5.5], dtype=F64))


@given(
    x=st.floats(-2.0, 40.0),
    y=st.floats(-2.0, 40.0),
    w=st.integers(1, 32),
    h=st.integers(1, 32),
    sx=st.floats(1.0, 32.0),
    sy=st.floats(1.0, 32.0),
)
def test_cells_pixels_round_trip(x, y, w, h, sx, sy):
    c = torch.tensor([[x, y]], dtype=F64)
    size = (w * sx, h * sy)
    back = pixels_to_cells(cells_to_pixels(c, (w, h), size), (w, h), size)
    torch.testing.assert_close(back, c)


@given(u=st.floats(-0.5, 255.5), v=st.floats(-0.5, 191.5), w=st.sampled_from([8, 16, 32]))
def test_cells_are_the_resized_image(u, v, w):
    # Independent check: the feature grid is the image resized to (w, h) cells, so a camera's
    # ``resized`` (pixel-area convention) must map pixels to the same cell coordinates.
    cam = Pinhole(fx=100.0, fy=100.0, cx=128.0, cy=96.0, width=256, height=192)
    h = w * 3 // 4
    pts = torch.cat(
        [
            (torch.tensor([u, v], dtype=torch.float32) - torch.tensor([128.0, 96.0])) / 100.0,
            torch.ones(1),
        ]
    )
    uv, _ = cam.project(pts[None])
    uv_cells, _ = cam.resized(w, h).project(pts[None])
    torch.testing.assert_close(pixels_to_cells(uv, (w, h), (256, 192)), uv_cells)


# ---------------------------------------------------------------------------------- depth
@given(
    seed=st.integers(0, 2**31 - 1),
    a=st.floats(0.1, 5.0),
    b=st.floats(-0.3, 0.3),
    c=st.floats(-0.3, 0.3),
)
def test_linear_depth_map_is_evaluated_at_the_soft_argmax(seed, a, b, c):
    # E[a + b x + c y] = a + b E[x] + c E[y] under any distribution.
    H = torch.randn(2, 3, 5, 6, dtype=F64, generator=torch.Generator().manual_seed(seed))
    coords, probs = soft_argmax(H, 1.7)
    cols, rows = grid(5, 6)
    D = (a + b * cols + c * rows).expand(2, 3, 5, 6)
    d = integrate_depth(D, probs)
    torch.testing.assert_close(d, a + b * coords[..., 0] + c * coords[..., 1])
    torch.testing.assert_close(
        integrate_depth(torch.full((3, 5, 6), a, dtype=F64), probs),
        torch.full((2, 3), a, dtype=F64),
    )


def test_integrate_depth_gradcheck():
    D = torch.rand(2, 3, 4, dtype=F64, requires_grad=True)
    P = torch.softmax(torch.randn(2, 12, dtype=F64), -1).reshape(2, 3, 4).requires_grad_(True)
    assert torch.autograd.gradcheck(integrate_depth, (D, P))


# ---------------------------------------------------------------------------------- end to end
def directions_pinhole(tx, ty):
    return torch.stack([tx, ty, torch.ones_like(tx)], -1)


@given(
    tx=st.lists(st.floats(-1.1, 1.1), min_size=3, max_size=3),
    ty=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    rng=st.lists(st.floats(0.1, 4.0), min_size=3, max_size=3),
    kind=st.sampled_from(["range", "z"]),
)
def test_end_to_end_pinhole_recovers_known_points(tx, ty, rng, kind):
    cam = pinhole()
    d = directions_pinhole(torch.tensor(tx, dtype=F64), torch.tensor(ty, dtype=F64))
    P = d / d.norm(dim=-1, keepdim=True) * torch.tensor(rng, dtype=F64)[:, None]  # (J, 3)
    # projection by hand (independent of the camera code)
    uv = torch.stack([100.0 * P[:, 0] / P[:, 2] + 127.5, 105.0 * P[:, 1] / P[:, 2] + 130.5], -1)
    cells = pixels_to_cells(uv, (16, 16), (256, 256))
    H = bilinear_logits(cells, 16, 16)
    depth = P.norm(dim=-1) if kind == "range" else P[:, 2]
    D = depth[:, None, None].expand(3, 16, 16)
    out = unproject_25d(cam, H, D, depth_kind=kind)
    assert isinstance(out, Keypoints25D) and out.valid.all()
    torch.testing.assert_close(out.uv, uv)
    torch.testing.assert_close(out.depth, depth)
    torch.testing.assert_close(out.points, P)


def test_end_to_end_gaussian_heatmap_float32_batched_cameras():
    # A realistic peaked heatmap (Gaussian, sigma 1.5 cells on a 64x64 grid) and a depth map that
    # is a plane through the true range: batched cameras (B,) against maps (B, J, h, w).
    B, J = 2, 4
    cams = Pinhole(
        fx=torch.tensor([90.0, 110.0]),
        fy=torch.tensor([95.0, 100.0]),
        cx=torch.tensor([127.5, 120.0]),
        cy=torch.tensor([127.5, 135.0]),
        width=256,
        height=256,
    )
    g = torch.Generator().manual_seed(0)
    t = torch.rand(B, J, 2, generator=g) * 1.0 - 0.5
    P = torch.cat([t, torch.ones(B, J, 1)], -1) * (0.5 + 2.0 * torch.rand(B, J, 1, generator=g))
    uv = torch.stack(
        [
            cams.fx[:, None] * P[..., 0] / P[..., 2] + cams.cx[:, None],
            cams.fy[:, None] * P[..., 1] / P[..., 2] + cams.cy[:, None],
        ],
        -1,
    )
    cells = pixels_to_cells(uv, (64, 64), (256, 256))
    cols, rows = grid(64, 64, torch.float32)
    H = -0.5 * ((cols - cells[..., 0, None, None]) ** 2 + (rows - cells[..., 1, None, None]) ** 2)
    rng = P.norm(dim=-1)
    D = rng[..., None, None] + 0.01 * (
        cols - cells[..., 0, None, None]
    )  # sloped, exact at the peak
    out = unproject_25d(cams, H, D, beta=1 / 1.5**2)
    assert out.points.shape == (B, J, 3) and out.points.dtype == torch.float32 and out.valid.all()
    torch.testing.assert_close(out.points, P, atol=1e-5, rtol=1e-5)
    # each camera of the batch was used for its own maps
    torch.testing.assert_close(
        unproject_25d(cams[1], H[1], D[1], beta=1 / 1.5**2).points, out.points[1]
    )


def test_camera_broadcasts_against_views():
    # cameras (V,) = left/right against maps (B, V, J, h, w)
    cams = Pinhole.stack([pinhole(), pinhole().replace(cx=torch.tensor(120.0, dtype=F64))])
    H = torch.randn(3, 2, 5, 8, 8, dtype=F64)
    D = torch.rand(3, 2, 5, 8, 8, dtype=F64) + 1.0
    out = unproject_25d(cams, H, D)
    assert (
        out.points.shape == (3, 2, 5, 3)
        and out.uv.shape == (3, 2, 5, 2)
        and out.valid.shape == (3, 2, 5)
    )
    torch.testing.assert_close(out.points[:, 1], unproject_25d(cams[1], H[:, 1], D[:, 1]).points)
    # cameras broadcast against the leading dims, never against J: 2 cameras x 1 map set of 5 joints
    out1 = unproject_25d(cams, H[0, 0], D[0, 0])
    assert out1.points.shape == (2, 5, 3) and out1.uv.shape == (2, 5, 2)
    assert out1.depth.shape == (2, 5) and out1.valid.shape == (2, 5)
    out3 = unproject_25d(pinhole(), H[0, 0], D)  # depth maps with more leading dims than heatmaps
    assert out3.points.shape == (3, 2, 5, 3) and out3.uv.shape == (3, 2, 5, 2)
    torch.testing.assert_close(out1.points[1], unproject_25d(cams[1], H[0, 0], D[0, 0]).points)
    # one depth map set shared over the batch dim broadcasts too
    out2 = unproject_25d(cams, H, D[:1])
    torch.testing.assert_close(out2.points[0], out.points[0])


def test_non_positive_depth_is_invalid_and_gradients_stay_finite():
    cam = pinhole()
    H = torch.randn(3, 4, 4, dtype=F64, requires_grad=True)
    D = torch.stack([torch.full((4, 4), 2.0), torch.full((4, 4), -1.0), torch.zeros(4, 4)]).double()
    D.requires_grad_(True)
    out = unproject_25d(cam, H, D)
    assert out.valid.tolist() == [True, False, False]
    out.points.sum().backward()
    assert torch.isfinite(H.grad).all() and torch.isfinite(D.grad).all()


def test_unproject_25d_gradcheck():
    cam = pinhole(size=64)
    H = torch.randn(2, 4, 5, dtype=F64, requires_grad=True)
    D = (torch.rand(2, 4, 5, dtype=F64) + 0.5).requires_grad_(True)
    beta = torch.tensor([0.8, 1.5], dtype=F64, requires_grad=True)
    for kind in ("range", "z"):
        fn = lambda h, d, b, k=kind: unproject_25d(cam, h, d, b, depth_kind=k)[:3]  # noqa: E731
        assert torch.autograd.gradcheck(fn, (H, D, beta))


# ---------------------------------------------------------------------------------- modules
def test_learnable_soft_argmax_beta_gets_gradients_and_stays_positive():
    lsa = LearnableSoftArgmax(3, init_beta=[0.5, 1.0, 2.0])
    torch.testing.assert_close(lsa.beta, torch.tensor([0.5, 1.0, 2.0]))
    H = torch.randn(4, 3, 6, 6, generator=torch.Generator().manual_seed(1))
    coords, probs = lsa(H)
    torch.testing.assert_close(coords, soft_argmax(H, torch.tensor([0.5, 1.0, 2.0]))[0])
    target = torch.zeros(4, 3, 2)
    ((coords - target) ** 2).sum().backward()
    g = lsa.log_beta.grad
    assert g is not None and torch.isfinite(g).all() and (g != 0).all()
    # a step that would drive beta = 1 - 1e3 * g far below zero leaves it positive in log space
    with torch.no_grad():
        lsa.log_beta -= 1e3 * g.abs().clamp(max=0.02)
    assert (lsa.beta > 0).all() and torch.isfinite(lsa(H)[0]).all()
    opt = torch.optim.SGD(lsa.parameters(), lr=10.0)
    for _ in range(3):
        opt.zero_grad()
        lsa(H)[0].pow(2).sum().backward()
        opt.step()
    assert (lsa.beta > 0).all()


def test_learnable_soft_argmax_learns_sharpness():
    # Fitting the coordinate of a blurred peak to the peak cell sharpens that joint only.
    torch.manual_seed(0)
    cols, rows = grid(9, 9, torch.float32)
    blob = -0.5 * ((cols - 2.0) ** 2 + (rows - 6.0) ** 2) / 4.0  # peak at (2, 6), std 2 at beta 1
    H = blob.expand(2, 9, 9)
    lsa = LearnableSoftArgmax(2)
    opt = torch.optim.Adam(lsa.parameters(), lr=0.1)
    target = torch.tensor([[2.0, 6.0], [2.0, 6.0]])
    for _ in range(50):
        opt.zero_grad()
        coords, _ = lsa(H)
        ((coords - target) ** 2).sum().backward()
        opt.step()
    assert (lsa.beta > 3.0).all()  # a blob clipped by the border is pulled inward until it sharpens
    assert ((lsa(H)[0] - target).norm(dim=-1) < 0.05).all()


def test_unproject25d_module_matches_function():
    mod = Unproject25D(3, init_beta=2.0, depth_kind="z").double()
    cam = pinhole()
    H = torch.randn(2, 3, 8, 8, dtype=F64)
    D = torch.rand(2, 3, 8, 8, dtype=F64) + 1.0
    out = mod(cam, H, D)
    ref = unproject_25d(cam, H, D, 2.0, depth_kind="z")
    for a, b in zip(out, ref, strict=True):
        torch.testing.assert_close(a, b)
    out.points.sum().backward()
    assert mod.soft_argmax.log_beta.grad is not None and (mod.soft_argmax.log_beta.grad != 0).all()


# ---------------------------------------------------------------------------------- errors
def test_bad_input_messages():
    cam = pinhole()
    H = torch.randn(2, 3, 4, 4)
    with pytest.raises(ValueError, match=r"heatmaps: expected shape \(\.\.\., J, h, w\)"):
        soft_argmax(torch.randn(4, 4))
    with pytest.raises(TypeError, match="heatmaps: expected a floating tensor"):
        soft_argmax(torch.ones(1, 4, 4, dtype=torch.int64))
    with pytest.raises(ValueError, match="beta"):
        soft_argmax(H, torch.ones(2))
    with pytest.raises(ValueError, match="depthmaps: expected shape"):
        integrate_depth(torch.rand(2, 3, 4, 5), soft_argmax(H)[1])
    with pytest.raises(ValueError, match="depthmaps: expected shape"):
        unproject_25d(cam, H, torch.rand(2, 3, 5, 4))
    with pytest.raises(ValueError, match="depthmaps: leading dims"):
        unproject_25d(cam, H, torch.rand(3, 3, 4, 4))
    with pytest.raises(ValueError, match="camera: batch_shape"):
        unproject_25d(pinhole((3,), dtype=torch.float32), H, torch.rand(2, 3, 4, 4))
    with pytest.raises(TypeError, match="camera: expected an egogeom CameraModel"):
        unproject_25d("pinhole", H, torch.rand(2, 3, 4, 4))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="depth_kind"):
        unproject_25d(cam, H, torch.rand(2, 3, 4, 4), depth_kind="depth")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="feature_size"):
        cells_to_pixels(torch.zeros(2), (0, 4), (64, 64))
    with pytest.raises(TypeError, match="image_size"):
        pixels_to_cells(torch.zeros(2), (4, 4), 64)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"coords: expected shape \(\.\.\., 2\)"):
        cells_to_pixels(torch.zeros(3), (4, 4), (64, 64))
    with pytest.raises(ValueError, match="init_beta"):
        LearnableSoftArgmax(3, init_beta=-1.0)
    with pytest.raises(ValueError, match="init_beta"):
        LearnableSoftArgmax(3, init_beta=[1.0, 2.0])
    with pytest.raises(ValueError, match="num_joints"):
        LearnableSoftArgmax(0)
    with pytest.raises(ValueError, match=r"J=2"):
        LearnableSoftArgmax(2)(H)
    with pytest.raises(ValueError, match=r"J=2"):
        Unproject25D(2)(cam, H, torch.rand(2, 3, 4, 4))


# ---------------------------------------------------------------------------------- fisheye (KB)
KB_K = (0.02, -0.005, 0.001, -0.0002)  # d' > 0 up to beyond 115 degrees


def kb_camera(batch=(), f=55.0, size=256, k=KB_K, dtype=F64):
    ft = torch.full(batch, f, dtype=dtype)
    return KannalaBrandt(
        fx=ft, fy=ft * 1.04, cx=(size - 1) / 2 + 1.0, cy=(size - 1) / 2 - 2.0,
        k=torch.tensor(k, dtype=dtype).expand(*batch, 4), skew=0.0, width=size, height=size,
    )  # fmt: skip


def kb_project_by_hand(P, f=55.0, size=256, k=KB_K):
    """The KB forward model written out (independent of the camera code), any angle."""
    r = P[..., :2].norm(dim=-1)
    theta = torch.atan2(r, P[..., 2])
    t2 = theta**2
    d = theta * (1 + k[0] * t2 + k[1] * t2**2 + k[2] * t2**3 + k[3] * t2**4)
    u = f * d * P[..., 0] / r + (size - 1) / 2 + 1.0
    v = 1.04 * f * d * P[..., 1] / r + (size - 1) / 2 - 2.0
    return torch.stack([u, v], -1)


@given(
    theta_deg=st.lists(st.floats(1.0, 115.0), min_size=4, max_size=4),
    phi=st.lists(st.floats(0.0, 2 * math.pi), min_size=4, max_size=4),
    rng=st.lists(st.floats(0.1, 3.0), min_size=4, max_size=4),
)
def test_end_to_end_kannala_brandt_recovers_points_past_90_degrees(theta_deg, phi, rng):
    cam = kb_camera()
    th = torch.tensor(theta_deg, dtype=F64).deg2rad()
    ph = torch.tensor(phi, dtype=F64)
    ray = torch.stack([th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()], -1)
    P = ray * torch.tensor(rng, dtype=F64)[:, None]
    uv = kb_project_by_hand(P)
    cells = pixels_to_cells(uv, (32, 32), (256, 256))
    assert ((cells >= 0) & (cells <= 31)).all()  # the test's own premise: joints inside the grid
    H = bilinear_logits(cells, 32, 32)
    D = P.norm(dim=-1)[:, None, None].expand(4, 32, 32)
    out = unproject_25d(cam, H, D)
    assert out.valid.all()
    torch.testing.assert_close(out.uv, uv)
    torch.testing.assert_close(out.points, P, atol=1e-9, rtol=1e-9)


def test_kannala_brandt_joint_beyond_90_degrees_batched_and_z_depth():
    # Two cameras (B,) and, per camera, joints at 30, 95 and 110 degrees off-axis.
    cams = kb_camera((2,))
    th = torch.tensor([30.0, 95.0, 110.0], dtype=F64).deg2rad()
    ph = torch.tensor([[0.3, 2.0, 4.0], [1.0, 3.5, 5.5]], dtype=F64)
    ray = torch.stack([th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos().expand(2, 3)], -1)
    P = ray * torch.tensor([[0.5], [1.5]], dtype=F64)[..., None]
    cells = pixels_to_cells(kb_project_by_hand(P), (32, 32), (256, 256))
    H = bilinear_logits(cells, 32, 32).requires_grad_(True)
    D = P.norm(dim=-1)[..., None, None].expand(2, 3, 32, 32).clone().requires_grad_(True)
    out = unproject_25d(cams, H, D)
    assert (
        out.valid.all() and (out.points[:, 1:, 2] < 0).all()
    )  # behind the image plane, still exact
    torch.testing.assert_close(out.points, P, atol=1e-9, rtol=1e-9)
    # "z" depth cannot describe rays at or past 90 degrees: flagged invalid, no NaN
    out_z = unproject_25d(cams, H, D, depth_kind="z")
    assert out_z.valid[:, 0].all() and not out_z.valid[:, 1:].any()
    assert torch.isfinite(out_z.points).all()
    (out.points.sum() + out_z.points.sum()).backward()
    assert torch.isfinite(H.grad).all() and torch.isfinite(D.grad).all()


def test_unproject_25d_gradcheck_kannala_brandt_past_90_degrees():
    cam = kb_camera(
        f=14.0, size=64
    )  # 8x8 cells of stride 8; 110 degrees lands at ~27 px from centre
    th = torch.tensor([100.0, 20.0], dtype=F64).deg2rad()
    P = torch.stack([th.sin() * 0.6, th.sin() * -0.8, th.cos()], -1)
    cells = pixels_to_cells(kb_project_by_hand(P, f=14.0, size=64), (8, 8), (64, 64))
    cols, rows = grid(8, 8)
    g = torch.Generator().manual_seed(3)
    H = -0.5 * ((cols - cells[:, 0, None, None]) ** 2 + (rows - cells[:, 1, None, None]) ** 2)
    H = (H + 0.1 * torch.randn(2, 8, 8, dtype=F64, generator=g)).requires_grad_(True)
    D = (1.0 + 0.1 * torch.rand(2, 8, 8, dtype=F64, generator=g)).requires_grad_(True)
    beta = torch.tensor([1.3, 0.7], dtype=F64, requires_grad=True)
    out = unproject_25d(cam, H, D, beta)
    assert out.valid.all() and out.points[0, 2] < 0  # the first joint is past 90 degrees
    fn = lambda h, d, b: unproject_25d(cam, h, d, b)[:3]  # noqa: E731
    assert torch.autograd.gradcheck(fn, (H, D, beta))


def test_docs_usage_example_runs():
    import pathlib
    import re

    doc = pathlib.Path(__file__).resolve().parents[1] / "docs" / "keypoints.md"
    code = re.findall(r"```python\n(.*?)```", doc.read_text(), re.S)
    assert len(code) == 1
    ns: dict = {}
    exec(code[0], ns)  # noqa: S102 - our own documentation
    assert ns["out"].points.shape == (8, 2, 15, 3) and ns["out_z"].valid.shape == (8, 2, 15)


# ------------------------------------------------------------------------------ unproject_cells
def test_unproject_cells_on_the_regular_grid_equals_unproject_25d():
    torch.manual_seed(0)
    cam = kb_camera((2,))
    heat = torch.randn(2, 3, 4, 4, dtype=F64) * 3
    depth = 0.5 + torch.rand(2, 3, 4, 4, dtype=F64)
    gy, gx = torch.meshgrid(torch.arange(4.0), torch.arange(4.0), indexing="ij")
    cells = torch.stack([gx, gy], -1).to(F64)  # (4, 4, 2) cell coordinates, row-major
    centres = cells_to_pixels(cells, (4, 4), (cam.width, cam.height))
    a = unproject_cells(cam, heat, depth, centres, 2.0)
    b = unproject_25d(cam, heat, depth, 2.0)
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x, y, atol=1e-12, rtol=0)
    flat = unproject_cells(cam, heat, depth, centres.reshape(16, 2), 2.0)
    torch.testing.assert_close(flat.points, a.points)


@given(st.integers(0, 5), st.floats(0.2, 4.0))
def test_unproject_cells_peaked_map_returns_that_cells_ray_at_its_depth(cell, d):
    cam = kb_camera()
    centres = torch.tensor(
        [[10.0, 20.0], [128.0, 128.0], [200.0, 40.0], [30.0, 230.0], [250.0, 250.0], [90.0, 5.0]],
        dtype=F64,
    )
    heat = torch.full((1, 1, 6), -1e4, dtype=F64)
    heat[..., cell] = 0.0
    kp = unproject_cells(cam, heat, torch.full((1, 1, 6), d, dtype=F64), centres)
    torch.testing.assert_close(kp.uv[0], centres[cell])  # J = 1, one 1 x 6 map
    ray, ok = cam.unproject(centres[cell][None])
    assert bool(kp.valid[0]) == bool(ok[0])
    if ok[0]:
        torch.testing.assert_close(kp.points[0], d * ray[0], atol=1e-9, rtol=0)


def test_unproject_cells_gradients_and_errors():
    cam = kb_camera()
    centres = torch.tensor([[60.0, 70.0], [140.0, 120.0], [180.0, 200.0]], dtype=F64)
    heat = torch.randn(2, 1, 3, dtype=F64, requires_grad=True)
    depth = (1.0 + torch.rand(2, 1, 3, dtype=F64)).requires_grad_()
    assert torch.autograd.gradcheck(
        lambda h, z: unproject_cells(cam, h, z, centres).points, (heat, depth)
    )
    with pytest.raises(ValueError, match="centres: expected shape"):
        unproject_cells(cam, heat, depth, centres[:2])
    with pytest.raises(TypeError, match="camera"):
        unproject_cells("cam", heat, depth, centres)  # type: ignore[arg-type]


@given(st.integers(1, 9), st.integers(1, 7), st.data())
def test_pixels_to_grid_reads_pixel_centres_exactly(W, H, data):
    from egogeom.keypoints import pixels_to_grid

    img = torch.arange(W * H, dtype=F64).reshape(1, 1, H, W)
    u, v = data.draw(st.integers(0, W - 1)), data.draw(st.integers(0, H - 1))
    g = pixels_to_grid(torch.tensor([[[[float(u), float(v)]]]], dtype=F64), W, H)
    out = torch.nn.functional.grid_sample(img, g, mode="bilinear", align_corners=False)
    assert abs(float(out) - float(img[0, 0, v, u])) < 1e-12  # grid_sample rounds back to pixels
    # the image edges map to -1 and +1
    edges = pixels_to_grid(torch.tensor([[-0.5, -0.5], [W - 0.5, H - 0.5]], dtype=F64), W, H)
    torch.testing.assert_close(edges, torch.tensor([[-1.0, -1.0], [1.0, 1.0]], dtype=F64))
