"""OCamCalib calib_results.txt <-> OCam, against the toolbox's own C projection written out here."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.io.formats import (
    ocam_from_toolbox,
    ocam_to_toolbox,
    read_ocamcalib_txt,
    write_ocamcalib_txt,
)

F64 = torch.float64
# a toolbox-style calibration of an 848 x 800 fisheye (made up, of the usual magnitudes)
SS = [-2.9e02, 0.0, 1.6e-03, -3.5e-06, 8.0e-09]
INVPOL = [430.0, 220.0, -30.0, 42.0, 10.0, -5.0, 30.0, -10.0, -40.0, 1.0, 35.0, 20.0, 4.0]
XC, YC = 390.9, 423.7  # row, column (from 0)
AFFINE = (0.9991, -0.000325, -0.000071)
H, W = 800, 848


def toolbox_world2cam(X, ss_inv, xc, yc, c, d, e):
    """The toolbox's C world2cam, in its frame (x along rows, z out of the scene)."""
    x, y, z = X[..., 0], X[..., 1], X[..., 2]
    norm = np.hypot(x, y)
    theta = np.arctan(z / norm)
    rho = sum(b * theta**i for i, b in enumerate(ss_inv))
    qx, qy = x / norm * rho, y / norm * rho
    return np.stack([qx * c + qy * d + xc, qx * e + qy + yc], -1)  # (row, col)


def toolbox_cam2world(m, ss, xc, yc, c, d, e):
    """The toolbox's C cam2world: (row, col) -> unit ray in its frame."""
    inv_det = 1.0 / (c - d * e)
    r, k = m[..., 0] - xc, m[..., 1] - yc
    x = inv_det * (r - d * k)
    y = inv_det * (-e * r + c * k)
    rho = np.hypot(x, y)
    z = sum(a * rho**i for i, a in enumerate(ss))
    v = np.stack([x, y, z], -1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _cam():
    return ocam_from_toolbox(SS, INVPOL, XC, YC, *AFFINE, H, W, dtype=F64)


def test_projection_is_the_toolbox_projection_in_the_library_frame():
    rng = np.random.default_rng(0)
    th = np.radians(rng.uniform(0, 95, 500))
    ph = rng.uniform(-np.pi, np.pi, 500)
    X = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)  # ours
    X_tb = np.stack([X[:, 1], X[:, 0], -X[:, 2]], -1)  # the toolbox frame
    row_col = toolbox_world2cam(X_tb, INVPOL, XC, YC, *AFFINE)
    uv, valid = _cam().project(torch.from_numpy(X))
    inside = valid.numpy()
    assert inside.mean() > 0.9
    np.testing.assert_allclose(uv.numpy()[inside], row_col[inside][:, ::-1], atol=1e-9, rtol=0)


def test_unprojection_is_the_toolbox_cam2world_in_the_library_frame():
    rng = np.random.default_rng(1)
    uv = np.stack([rng.uniform(100, 750, 300), rng.uniform(100, 700, 300)], -1)
    rays, valid = _cam().unproject(torch.from_numpy(uv))
    assert bool(valid.all())
    ref_tb = toolbox_cam2world(uv[:, ::-1], SS, XC, YC, *AFFINE)
    ref = np.stack([ref_tb[:, 1], ref_tb[:, 0], -ref_tb[:, 2]], -1)
    np.testing.assert_allclose(rays.numpy(), ref, atol=1e-12, rtol=0)


def test_default_radius_lets_every_pixel_unproject():
    cam = _cam()
    corners = torch.tensor(
        [[-0.5, -0.5], [W - 0.5, H - 0.5], [W - 0.5, -0.5], [0.0, 0.0]], dtype=F64
    )
    assert bool(cam.unproject(corners)[1].all())
    assert math.isclose(
        float(ocam_from_toolbox(SS, INVPOL, XC, YC, *AFFINE, H, W, radius=300.0).radius), 300.0
    )


@given(st.floats(0.98, 1.02), st.floats(-1e-3, 1e-3), st.floats(-1e-3, 1e-3), st.floats(300, 500))
@settings(max_examples=25, deadline=None)
def test_file_round_trip(tmp_path_factory, c, d, e, xc):
    path = tmp_path_factory.mktemp("ocam") / "calib_results.txt"
    cam = ocam_from_toolbox(SS, INVPOL, xc, YC, c, d, e, H, W, dtype=F64)
    write_ocamcalib_txt(path, cam)
    back = read_ocamcalib_txt(path, radius=float(cam.radius), dtype=F64)
    for n, t in cam.params().items():
        torch.testing.assert_close(back.params()[n], t, atol=1e-12, rtol=1e-12)
    p = ocam_to_toolbox(back)
    np.testing.assert_allclose(p["ss"], SS, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(p["invpol"], INVPOL, rtol=1e-12)
    assert math.isclose(p["c"], c) and math.isclose(p["xc"], xc)
    assert (p["height"], p["width"]) == (H, W)


def test_reads_the_toolbox_layout_and_names_bad_files(tmp_path):
    path = tmp_path / "calib_results.txt"
    text = (
        "#polynomial coefficients for the DIRECT mapping function (ocam_model.ss in MATLAB). "
        "These are used by cam2world\n\n"
        f"{len(SS)} " + " ".join(f"{v:e}" for v in SS) + " \n\n"
        "#polynomial coefficients for the inverse mapping function (ocam_model.invpol in "
        "MATLAB). These are used by world2cam\n\n"
        f"{len(INVPOL)} " + " ".join(f"{v:f}" for v in INVPOL) + " \n\n"
        '#center: "row" and "column", starting from 0 (C convention)\n\n'
        f"{XC:f} {YC:f}\n\n"
        '#affine parameters "c", "d", "e"\n\n'
        f"{AFFINE[0]:f} {AFFINE[1]:f} {AFFINE[2]:f}\n\n"
        '#image size: "height" and "width"\n\n'
        f"{H} {W}\n"
    )
    path.write_text(text)
    cam = read_ocamcalib_txt(path, dtype=F64)
    assert (cam.width, cam.height) == (W, H)
    assert math.isclose(float(cam.xc), YC) and math.isclose(float(cam.yc), XC)
    path.write_text(text.replace(f"{len(SS)} ", f"{len(SS) + 1} ", 1))
    with pytest.raises(ValueError, match="ss: the first number must count"):
        read_ocamcalib_txt(path)
    path.write_text(text.replace(f"{H} {W}", f"{H} {W}.5"))
    with pytest.raises(ValueError, match="image size"):
        read_ocamcalib_txt(path)
    path.write_text("#only a comment\n1 2 3\n")
    with pytest.raises(ValueError, match="expected 5 numeric lines"):
        read_ocamcalib_txt(path)
    with pytest.raises(ValueError, match="cannot read"):
        read_ocamcalib_txt(tmp_path / "missing.txt")
    with pytest.raises(ValueError, match="c: the toolbox"):
        ocam_from_toolbox(SS, INVPOL, XC, YC, -1.0, 0.0, 0.0, H, W)
