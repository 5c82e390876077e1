"""Non-finite inputs at the camera boundary: valid=False, finite placeholders, zero gradients."""

from __future__ import annotations

import pytest
import torch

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
NAN, INF = float("nan"), float("inf")


NAMES = ["kb", "pinhole", "ds", "ucm", "eucm", "f624", "prism", "fov", "ocam"]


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
    if name == "fov":
        return FOV(fx, fy, cx, cy, omega=alpha, width=W, height=H), [fx, alpha]
    if name == "prism":
        p, s = t([1e-4, 0.0], [2e-4, -1e-4])
        cam = ThinPrismFisheye(fx=fx, fy=fy, cx=cx, cy=cy, k=k, p=p, s=s, width=W, height=H)
        return cam, [fx, k, p, s]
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


# ---------------------------------------------------------------------------- overflow
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("scale", [1e-200, 1e-30, 1e30, 1e155, 1e300])
def test_projection_is_scale_free_no_overflow_or_underflow(name, scale):
    """Every model projects directions: a point far beyond float64's squares (1e155) or below
    them (1e-200) projects like the unit-scale point, with the gradient scaled by 1 / scale."""
    cam, _ = make(name)
    dirs = torch.tensor([(0.1, 0.2, 1.0), (0.9, -0.4, 0.3), (0.0, 0.0, 1.0)], dtype=F64)
    uv1, ok1 = cam.project(dirs)
    far = (dirs * scale).requires_grad_(True)
    uv, ok = cam.project(far)
    assert ok.tolist() == ok1.tolist() and ok1.any()
    torch.testing.assert_close(uv, uv1, rtol=1e-12, atol=1e-9)
    uv[ok].sum().backward()
    near = dirs.clone().requires_grad_(True)
    uvn, _ = cam.project(near)
    uvn[ok].sum().backward()
    torch.testing.assert_close(far.grad * scale, near.grad, rtol=1e-9, atol=1e-9)


def test_kannala_brandt_overflow_reproducers_project_exactly():
    K = torch.tensor([[100.0, 0, 128], [0, 100.0, 128], [0, 0, 1]])
    for dtype, big in ((F64, 1e155), (torch.float32, 1e20)):
        kb = KannalaBrandt.from_K_d(
            K.to(dtype), torch.tensor([0.01, 0, 0, 0], dtype=dtype), 256, 256
        )
        uv, ok = kb.project(torch.tensor([[big, 0.0, big], [1.0, 0.0, 1.0]], dtype=dtype))
        assert ok.all() and torch.equal(uv[0], uv[1]) and uv[0, 0] > 200  # 45 deg, not the centre


# ---------------------------------------------------------------------------- batch / dtype
def test_batch_and_dtype_mismatches_name_both_arguments():
    from egogeom import frames, se3

    eye3, eye2 = torch.eye(4).repeat(3, 1, 1), torch.eye(4).repeat(2, 1, 1)
    with pytest.raises(ValueError, match=r"transform_points: batch dims .*T \(3,\), points \(2,\)"):
        se3.transform_points(eye3, torch.zeros(2, 5, 3))
    with pytest.raises(
        ValueError, match=r"transform_points: dtypes differ \(T float64, points float32"
    ):
        se3.transform_points(torch.eye(4, dtype=F64), torch.zeros(5, 3))
    with pytest.raises(ValueError, match=r"transform_directions: batch dims"):
        se3.transform_directions(eye3, torch.zeros(2, 5, 3))
    with pytest.raises(ValueError, match=r"compose: batch dims .*Ts\[0\] \(3,\), Ts\[1\] \(2,\)"):
        se3.compose(eye3, eye2)
    with pytest.raises(
        ValueError, match=r"compose: dtypes differ \(Ts\[0\] float64, Ts\[1\] float32"
    ):
        se3.compose(torch.eye(4, dtype=F64), torch.eye(4))
    with pytest.raises(ValueError, match=r"middle_frame: batch dims .*T_world_left \(3,\)"):
        frames.middle_frame(eye3, eye2)
    with pytest.raises(ValueError, match="middle_frame: dtypes differ"):
        frames.middle_frame(torch.eye(4, dtype=F64), torch.eye(4))
    with pytest.raises(ValueError, match=r"floor_frame: batch dims .*floor_height \(2,\)"):
        frames.floor_frame(eye3, floor_height=torch.zeros(2))
    K = torch.tensor([[80.0, 0, 63.5], [0, 80.0, 63.5], [0, 0, 1]]).repeat(3, 1, 1)
    kb = KannalaBrandt.from_K_d(K, torch.zeros(3, 4), 128, 128)  # batch (3,)
    with pytest.raises(ValueError, match=r"project: batch dims .*camera \(3,\), points \(2,\)"):
        kb.project(torch.ones(2, 5, 3))
    with pytest.raises(ValueError, match=r"unproject: batch dims .*camera \(3,\), uv \(2,\)"):
        kb.unproject(torch.ones(2, 5, 2))
    assert kb.project(torch.ones(5, 3))[0].shape == (3, 5, 2)  # (N, 3) against batch (3,)
    # broadcasting that is legal still works
    assert se3.transform_points(eye3[:1], torch.zeros(3, 5, 3)).shape == (3, 5, 3)
    assert frames.floor_frame(eye3, floor_height=torch.zeros(3)).shape == (3, 4, 4)


# ---------------------------------------------------------------------------- scalars, empties
def test_non_finite_scalars_and_empty_inputs_raise_naming_the_argument():
    from egogeom import frames, keypoints, se3

    T = torch.eye(4).repeat(5, 1, 1)
    with pytest.raises(ValueError, match="floor_height: contains NaN"):
        frames.floor_frame(T, floor_height=NAN)
    with pytest.raises(ValueError, match="offset: contains NaN or infinite"):
        frames.floor_frame(T, offset=INF)
    for beta in (INF, NAN, -INF):
        with pytest.raises(ValueError, match="beta: expected a finite temperature"):
            keypoints.soft_argmax(torch.zeros(1, 2, 4, 4), beta)
    with pytest.raises(ValueError, match="heatmaps: expected maps of at least one cell"):
        keypoints.soft_argmax(torch.zeros(1, 1, 0, 4), 1.0)
    for fn in (se3.matrix_to_quaternion, se3.matrix_to_axis_angle, se3.log_so3):
        with pytest.raises(ValueError, match="R: expected rotations"):
            fn(torch.ones(3, 3))
        with pytest.raises(ValueError, match="R: contains NaN"):
            fn(torch.full((3, 3), NAN))
        fn(torch.ones(3, 3), check=False)  # the documented opt-out for hot loops
    with pytest.raises(ValueError, match="R: expected rotations"):
        se3.matrix_to_quaternion(-torch.eye(3))  # a reflection, det -1
    with pytest.raises(ValueError, match="points_cam: expected at least one step"):
        frames.align_to_latest_floor(
            torch.zeros(0, 2, 15, 3), torch.eye(4).repeat(0, 1, 1), torch.eye(4).repeat(2, 1, 1)
        )


def test_camera_dicts_and_evaluator_names_name_the_field():
    from egogeom.cameras import camera_from_dict
    from egogeom.metrics import Evaluator

    d = {"model": "pinhole", "fx": 1.0, "fy": 1.0, "cx": 1.0, "cy": 1.0, "width": 4, "height": 4}
    with pytest.raises(TypeError, match="Pinhole.fx: expected a tensor or numbers, got str"):
        camera_from_dict({**d, "fx": "a"})
    for bad in ("x", 4.5, NAN, True):
        with pytest.raises(ValueError, match="Pinhole.width: expected a positive integer"):
            camera_from_dict({**d, "width": bad})
    assert camera_from_dict({**d, "width": 4.0}).width == 4
    ev = Evaluator()
    x = torch.zeros(4, 15, 3)
    for bad in (None, [1], 3):
        with pytest.raises(TypeError, match="sequence: expected a name or a sequence of 1 names"):
            ev.update(x, x, sequence=bad, action="a", frame_index=0)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- dataset values
def _corrupt(root, what):
    """Damages one stored value of the toy dataset's action; returns the file it touched."""
    import json

    import numpy as np

    from egogeom.io import layout

    act = layout.action_dir(root, "actor00_seq1", "walk")

    def edit(path, key, fn):
        z = dict(np.load(path))
        z[key] = fn(z[key].copy())
        np.savez(path, **z)
        return path

    def set_nan(a):
        a.flat[1] = np.nan
        return a

    if what == "complex joints":
        return edit(layout.joints_3d_path(act), "translations", lambda a: a.astype(np.complex64))
    if what == "nan joints":
        return edit(layout.joints_3d_path(act), "translations", set_nan)
    if what == "half masks":
        return edit(layout.joints_view_path(act, "left"), "masks", lambda a: a * 0.5)
    if what == "nan device pose":
        return edit(layout.on_device_pose_path(act, "middle"), "translations", set_nan)
    if what == "non-rigid pose":
        return edit(layout.pose_path(act, "left"), "rotations", lambda a: a * 1.1)
    if what == "non-rigid rig":
        return edit(
            layout.transform_path(root, "actor00_seq1", "left"), "rotations", lambda a: a * 2
        )
    if what == "parent 999":
        p = layout.index_tree_path(root, "actor00_seq1")
        tree = json.loads(p.read_text())
        tree[3][0] = 999
        p.write_text(json.dumps(tree))
        return p
    raise AssertionError(what)


CORRUPTIONS = {
    "complex joints": "translations: expected real numbers, got complex",
    "nan joints": "translations: 1 NaN/infinite values",
    "half masks": "masks: .* values other than 0 and 1",
    "nan device pose": "pose: 1 NaN/infinite values",
    "non-rigid pose": "pose: rotations not rigid",
    "non-rigid rig": "transform: rotations not rigid",
    "parent 999": "row 3 .*parent 999 is not a joint",
}


@pytest.fixture
def toy_root(tmp_path):
    from egogeom.io.toy import write_toy_dataset

    write_toy_dataset(
        tmp_path, sequences=("actor00_seq1",), actions=("walk",), n_frames=4,
        image_size=(24, 16), seed=9,
    )  # fmt: skip
    return tmp_path


@pytest.mark.parametrize("what", sorted(CORRUPTIONS))
def test_reader_refuses_what_check_reports_naming_file_and_field(toy_root, what):
    import re

    from egogeom.io import DatasetError, FrameReader
    from egogeom.io.check import check_dataset

    path = _corrupt(toy_root, what)
    message = CORRUPTIONS[what]
    report = check_dataset(toy_root)
    assert any(p.path == path and re.search(message, p.message) for p in report.problems), [
        str(p) for p in report.problems
    ]
    reader = FrameReader(toy_root)
    with pytest.raises(DatasetError, match=message) as err:
        reader.meta("actor00_seq1")
        reader.action("actor00_seq1", "walk")
    assert err.value.path == path
    if what != "parent 999":  # the index tree is structure, not a value: never served
        lenient = FrameReader(toy_root, strict=False)
        lenient.meta("actor00_seq1")
        lenient.action("actor00_seq1", "walk")


def test_reader_names_frames_and_intrinsics_of_different_sizes(toy_root):
    import json

    from egogeom.io import DatasetError, FrameDataset, layout

    p = layout.intrinsics_path(toy_root, "actor00_seq1", "left")
    d = json.loads(p.read_text())
    d["width"], d["height"] = 48, 32
    p.write_text(json.dumps(d))
    with pytest.raises(DatasetError, match=r"egocam_left.json is for 48x32 but egocam_right.json"):
        FrameDataset(toy_root, images=True)[0]
    with pytest.raises(DatasetError, match=r"frame is 24x16 but the intrinsics .* are for 48x32"):
        FrameDataset(toy_root, views=("left",), images=True)[0]


def test_index_tree_parents_must_be_joints_without_cycles(tmp_path):
    from egogeom.io import DatasetError
    from egogeom.io.meta import parse_index_tree

    p = tmp_path / "index_tree.json"
    ok = [[None, "a"], ["a", "b"], [1, "c"]]  # parents by name or by row
    assert parse_index_tree(ok, p)[1] == ("a", "b", "c")
    for tree, message in (
        ([[None, "a"], ["z", "b"]], "row 1 .*parent 'z' is not a joint"),
        ([[None, "a"], [5, "b"]], "row 1 .*parent 5 is not a joint"),
        ([["b", "a"], ["a", "b"]], "no root joint"),
        ([[None, "a"], ["c", "b"], ["b", "c"]], "parents of row 1 .* form a cycle"),
        ([[None, "a"], [1.5, "b"]], "row 1: parent 1.5 is not null"),
    ):
        with pytest.raises(DatasetError, match=message):
            parse_index_tree(tree, p)
