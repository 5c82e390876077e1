"""Kalibr camchain YAML: every supported model round-trips, the omni -> UCM map against Mei's
formula written out by hand, a camchain as Kalibr writes it, and clear refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.cameras import EUCM, FOV, UCM, DoubleSphere, KannalaBrandt, Pinhole
from egogeom.io.formats import (
    camera_from_kalibr,
    camera_to_kalibr,
    read_kalibr_camchain,
    write_kalibr_camchain,
)

D64 = torch.float64

CAMERAS = {
    "pinhole": Pinhole(410.0, 412.0, 319.5, 241.0, width=640, height=480),
    "pinhole-equi": KannalaBrandt.from_K_d(
        np.array([[280.0, 0, 320.2], [0, 281.0, 239.7], [0, 0, 1]]),
        np.array([0.021, -0.004, 0.0012, -0.0003]),
        640,
        480,
    ),
    "pinhole-fov": FOV(300.0, 301.0, 320.5, 239.5, omega=0.92, width=640, height=480),
    "ds": DoubleSphere(312.0, 311.0, 321.0, 238.0, xi=-0.17, alpha=0.59, width=640, height=480),
    "eucm": EUCM(350.0, 349.0, 318.0, 242.0, alpha=0.62, beta=1.05, width=640, height=480),
    "ucm": UCM(260.0, 261.0, 320.0, 240.0, alpha=0.55, width=640, height=480),
}

KALIBR_TEXT = """\
cam0:
  T_cam_imu:
  - [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975]
  - [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768]
  - [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [1]
  camera_model: pinhole
  distortion_coeffs: [-0.0054, 0.0123, -0.0091, 0.0021]
  distortion_model: equidistant
  intrinsics: [458.654, 457.296, 367.215, 248.375]
  resolution: [752, 480]
  rostopic: /cam0/image_raw
cam1:
  T_cn_cnm1:
  - [0.999997256477881, 0.002312067192424, 0.000376008102415, -0.110073808127187]
  - [-0.002317135723281, 0.999898048506644, 0.014089835846648, 0.000399121547014]
  - [-0.000343393120525, -0.014090668452714, 0.999900662637729, -0.000853702503357]
  - [0.0, 0.0, 0.0, 1.0]
  cam_overlaps: [0]
  camera_model: ds
  distortion_coeffs: []
  distortion_model: none
  intrinsics: [-0.2, 0.6, 350.0, 349.5, 376.0, 240.0]
  resolution: [752, 480]
  rostopic: /cam1/image_raw
"""


def _points(n: int = 200, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    d = torch.randn(n, 3, generator=g, dtype=D64)
    d[:, 2] = d[:, 2].abs() + 0.3  # in front: every model here projects them
    return d


@pytest.mark.parametrize("name", sorted(CAMERAS))
def test_every_model_round_trips_through_a_file(name, tmp_path):
    cam = CAMERAS[name].to(D64)
    path = write_kalibr_camchain(tmp_path / "camchain.yaml", [cam])
    back = read_kalibr_camchain(path, dtype=D64).cameras["cam0"]
    assert type(back) is type(cam) and (back.width, back.height) == (640, 480)
    for n, t in cam.params().items():
        if n == "theta_limit":
            continue  # Kalibr stores no angular limit
        torch.testing.assert_close(back.params()[n].to(D64), t, atol=1e-9, rtol=0)
    uv, ok = cam.project(_points())
    uv2, ok2 = back.to(D64).project(_points())
    assert torch.equal(ok, ok2)
    torch.testing.assert_close(uv2[ok], uv[ok], atol=1e-6, rtol=0)


@settings(deadline=None, max_examples=40)
@given(st.floats(0.0, 3.0), st.floats(150.0, 600.0), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0))
def test_omni_is_meis_model_as_written_out(xi, f, x, y):
    cam = camera_from_kalibr(
        {
            "camera_model": "omni",
            "intrinsics": [xi, f, 0.9 * f, 320.0, 240.0],
            "distortion_model": "none",
            "distortion_coeffs": [],
            "resolution": [640, 480],
        },
        dtype=D64,
    )
    assert isinstance(cam, UCM)
    p = np.array([x, y, 1.0])
    d = np.linalg.norm(p)
    u = f * p[0] / (p[2] + xi * d) + 320.0  # Mei: project onto the unit sphere, shift by xi
    v = 0.9 * f * p[1] / (p[2] + xi * d) + 240.0
    uv, ok = cam.to(D64).project(torch.tensor(p[None], dtype=D64))
    assert bool(ok[0])
    np.testing.assert_allclose(uv[0].numpy(), [u, v], rtol=1e-9, atol=1e-7)
    back = camera_to_kalibr(cam.to(D64))
    np.testing.assert_allclose(back["intrinsics"], [xi, f, 0.9 * f, 320.0, 240.0], rtol=1e-9)


def test_a_camchain_as_kalibr_writes_it(tmp_path):
    path = tmp_path / "camchain-imucam.yaml"
    path.write_text(KALIBR_TEXT)
    chain = read_kalibr_camchain(path)
    assert list(chain.cameras) == ["cam0", "cam1"]
    cam0, cam1 = chain.cameras["cam0"], chain.cameras["cam1"]
    assert isinstance(cam0, KannalaBrandt) and isinstance(cam1, DoubleSphere)
    assert float(cam0.fx) == pytest.approx(458.654) and float(cam0.k[3]) == pytest.approx(0.0021)
    assert float(cam1.xi) == pytest.approx(-0.2) and float(cam1.alpha) == pytest.approx(0.6)
    assert float(cam1.cx) == pytest.approx(376.0) and (cam1.width, cam1.height) == (752, 480)
    T10 = chain.T_cn_cnm1["cam1"]
    np.testing.assert_allclose(chain.T_cam0_cam("cam1") @ T10, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(chain.T_cam0_cam("cam0"), np.eye(4))
    # cam1 sits about 11 cm along cam0's +x (a horizontal stereo pair)
    assert chain.T_cam0_cam("cam1")[0, 3] == pytest.approx(0.110, abs=1e-3)
    out = write_kalibr_camchain(tmp_path / "again.yaml", [cam0, cam1], [T10])
    again = read_kalibr_camchain(out)
    np.testing.assert_allclose(again.T_cn_cnm1["cam1"], T10, atol=1e-12)
    assert float(again.cameras["cam1"].alpha) == pytest.approx(0.6)


def test_fov_is_kalibrs_pinhole_fov_as_written_out():
    block = {
        "camera_model": "pinhole",
        "intrinsics": [300.0, 301.0, 320.5, 239.5],
        "distortion_model": "fov",
        "distortion_coeffs": [0.92],
        "resolution": [640, 480],
    }
    cam = camera_from_kalibr(block, dtype=torch.float64)
    assert isinstance(cam, FOV)
    x, y, z = 0.3, -0.2, 1.0  # Kalibr's formula, in front of the lens
    ru = math.hypot(x / z, y / z)
    rd = math.atan(2.0 * ru * math.tan(0.92 / 2.0)) / 0.92
    expected = [300.0 * x / z * rd / ru + 320.5, 301.0 * y / z * rd / ru + 239.5]
    uv, ok = cam.project(torch.tensor([[x, y, z]], dtype=torch.float64))
    assert bool(ok.all())
    np.testing.assert_allclose(uv[0].numpy(), expected, atol=1e-10)
    assert camera_to_kalibr(cam)["distortion_coeffs"] == [pytest.approx(0.92)]


def test_unsupported_and_broken_files_are_refused(tmp_path):
    radtan = {
        "camera_model": "pinhole",
        "intrinsics": [400.0, 400.0, 320.0, 240.0],
        "distortion_model": "radtan",
        "distortion_coeffs": [0.1, -0.05, 0.001, 0.0],
        "resolution": [640, 480],
    }
    with pytest.raises(ValueError, match="radtan"):
        camera_from_kalibr(radtan)
    with pytest.raises(ValueError, match="radtan"):
        camera_from_kalibr({**radtan, "camera_model": "omni", "intrinsics": [0.8, 400, 400, 3, 2]})
    with pytest.raises(ValueError, match="needs 6 values"):
        camera_from_kalibr({**radtan, "camera_model": "ds", "distortion_model": "none"})
    with pytest.raises(ValueError, match="camera_model 'kb4'"):
        camera_from_kalibr({**radtan, "camera_model": "kb4"})
    with pytest.raises(ValueError, match="resolution"):
        camera_from_kalibr({**radtan, "distortion_model": "none", "resolution": [640.5, 480]})
    with pytest.raises(ValueError, match="missing keys"):
        camera_from_kalibr({"camera_model": "pinhole"})
    bad = tmp_path / "bad.yaml"
    bad.write_text(KALIBR_TEXT.replace("  T_cn_cnm1:\n", "  T_other:\n"))
    with pytest.raises(ValueError, match="cam1: missing T_cn_cnm1"):
        read_kalibr_camchain(bad)
    bad.write_text(KALIBR_TEXT.replace("0.999997256477881", "1.5"))
    with pytest.raises(ValueError, match="not a rigid transform"):
        read_kalibr_camchain(bad)
    bad.write_text("cam1:\n  camera_model: pinhole\n")
    with pytest.raises(ValueError, match="cam0, cam1"):
        read_kalibr_camchain(bad)
    bad.write_text("cam0: [unclosed\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        read_kalibr_camchain(bad)
    from tests.test_cameras_ocam import make_ocam

    with pytest.raises(ValueError, match="no model for OCam"):
        camera_to_kalibr(make_ocam())
    with pytest.raises(ValueError, match="expected 1 transforms"):
        write_kalibr_camchain(tmp_path / "x.yaml", [CAMERAS["pinhole"]] * 2)
    assert not (tmp_path / "x.yaml").exists()
    with pytest.raises(ValueError, match="unbatched"):
        camera_to_kalibr(Pinhole.stack([CAMERAS["pinhole"]] * 2))


def test_kalibr_intrinsics_slots_are_distinct():
    # xi vs alpha (ds) and alpha vs beta (eucm) land in their own fields, not swapped
    for name, want in (("ds", (-0.17, 0.59)), ("eucm", (0.62, 1.05))):
        block = camera_to_kalibr(CAMERAS[name].to(D64))
        assert block["intrinsics"][:2] == pytest.approx(list(want))
        assert block["intrinsics"][2:4] == pytest.approx(
            [float(CAMERAS[name].fx), float(CAMERAS[name].fy)]
        )
    assert math.isclose(camera_to_kalibr(CAMERAS["pinhole-equi"])["distortion_coeffs"][0], 0.021)
