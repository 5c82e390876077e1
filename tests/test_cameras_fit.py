"""Least-squares model conversion (egogeom.cameras.fit)."""

import functools
import json
import math

import numpy as np
import pytest
import torch

from egogeom.cameras import EUCM, UCM, DoubleSphere, KannalaBrandt, OCam, Pinhole
from egogeom.cameras.fit import fit, sample_rays

F64 = torch.float64


def angle(a, b):
    return torch.atan2(torch.linalg.cross(a, b).norm(dim=-1), (a * b).sum(-1))


@functools.cache
def ocam_calibration():
    """An EgoWholeBody-like calibration: 1024 x 1024, rho = 512 px at 95 degrees, W2C and C2W fitted
    separately with numpy.polyfit (as the toolbox does), with a small affine term."""
    k = -0.02
    f = 512 / (math.radians(95) * (1 + k * math.radians(95) ** 2))
    phi = np.linspace(0, math.radians(100), 2000)
    rho = f * phi * (1 + k * phi**2)
    w2c = np.polyfit(phi - math.pi / 2, rho, 12)[::-1]
    z = np.where(phi > 0, -rho / np.tan(np.maximum(phi, 1e-12)), -f)
    c2w = np.polyfit(rho, z, 5)[::-1]
    return {
        "name": "fisheye", "size": [1024, 1024], "imageCircleRadius": 512,
        "intrinsic": [[1, 0, 511.3, 0], [0, 1, 509.8, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
        "polynomialC2W": c2w.tolist(), "polynomialW2C": w2c.tolist(),
        "affine": [1.0008, 2.1e-4, -3.5e-4],
    }  # fmt: skip


def kb_camera():
    return KannalaBrandt(
        fx=torch.tensor(280.0, dtype=F64), fy=281.0, cx=511.5, cy=510.0,
        k=torch.tensor([0.02, -0.01, 0.003, -0.0005], dtype=F64), skew=0.0,
        theta_limit=math.radians(100), width=1024, height=1024,
    )  # fmt: skip


def eucm_camera():
    return EUCM(
        fx=torch.tensor(150.0, dtype=F64),
        fy=152.0,
        cx=320.2,
        cy=241.0,
        alpha=0.6,
        beta=1.2,
        width=640,
        height=480,
    )


SELF_FITS = [
    eucm_camera,
    lambda: DoubleSphere(
        fx=torch.tensor(160.0, dtype=F64),
        fy=162.0,
        cx=320.2,
        cy=241.0,
        xi=-0.2,
        alpha=0.6,
        width=640,
        height=480,
    ),
    lambda: DoubleSphere(
        fx=torch.tensor(120.0, dtype=F64),
        fy=121.0,
        cx=320.2,
        cy=241.0,
        xi=0.3,
        alpha=0.6,
        width=640,
        height=480,
    ),
    lambda: UCM(
        fx=torch.tensor(200.0, dtype=F64),
        fy=199.0,
        cx=330.0,
        cy=236.0,
        alpha=0.45,
        width=640,
        height=480,
    ),
    kb_camera,
]


@pytest.mark.parametrize("make", SELF_FITS)
def test_fitting_a_model_to_itself_recovers_its_parameters(make):
    cam = make()
    fitted, residual = fit(cam, type(cam), n=256)
    assert residual < 1e-9
    for n, t in cam.params().items():
        torch.testing.assert_close(getattr(fitted, n), t, rtol=1e-7, atol=1e-9)


def test_double_sphere_fitted_to_eucm_and_kb_reaches_a_small_residual():
    eucm = EUCM(
        fx=torch.tensor(250.0, dtype=F64),
        fy=252.0,
        cx=320.2,
        cy=241.0,
        alpha=0.62,
        beta=1.1,
        width=640,
        height=480,
    )
    ds, residual = fit(eucm, DoubleSphere, n=400)
    assert residual < math.radians(0.1)
    ds, residual = fit(kb_camera(), DoubleSphere, n=400)
    assert residual < math.radians(0.1)
    # the residual is what it says: the largest angle between the fitted and the source's rays
    uv, rays = sample_rays(kb_camera(), n=400)
    back, ok = ds.unproject(uv)
    assert ok.all()
    assert float(angle(back, rays).max()) == pytest.approx(residual, rel=1e-9)


def test_ocam_calibration_converted_to_kannala_brandt(tmp_path):
    path = tmp_path / "fisheye.calibration.json"
    path.write_text(json.dumps(ocam_calibration()))
    ocam = OCam.from_json(path, dtype=F64)
    kb, residual = fit(ocam, KannalaBrandt, n=400)
    # reported, and about the OCam's own C2W/W2C inconsistency (it fits both directions)
    own = float(ocam.round_trip_residual())
    assert 0 < residual < math.radians(0.05) and residual < 2 * own
    # skew stays 0, and the KB is valid as far as the OCam was (its image circle)
    assert float(kb.skew) == 0.0 and float(kb.theta_limit) == pytest.approx(float(ocam.theta_max))
    # the fitted KB reprojects OCam rays to the OCam's pixels, also past 90 degrees
    theta = torch.tensor([0.1, 0.8, 1.4, 1.6], dtype=F64)
    rays = torch.stack([torch.sin(theta), 0.5 * torch.sin(theta), torch.cos(theta)], -1)
    uv_o, _ = ocam.project(rays)
    uv_k, ok = kb.project(rays)
    assert ok.all() and (uv_k - uv_o).norm(dim=-1).max() < 0.5


def test_fit_pinhole_reports_a_large_residual_when_the_model_cannot_fit():
    ocam = OCam.from_json(ocam_calibration(), dtype=F64)
    _, narrow = fit(ocam, Pinhole, n=400, max_theta=0.2)
    _, wide = fit(ocam, Pinhole, n=400, max_theta=1.2)
    assert narrow < math.radians(0.2) and wide > math.radians(1.0)


def test_fixed_and_initial_values_and_dtype():
    cam = eucm_camera()
    fitted, _ = fit(cam.to(torch.float32), EUCM, n=100, fixed=("beta",), beta=1.0)
    assert fitted.dtype == torch.float32
    assert float(fitted.beta) == 1.0
    fitted, residual = fit(cam, UCM, n=100, fixed=("cx", "cy"), cx=300.0, max_iter=10)
    assert float(fitted.cx) == 300.0 and residual > 1e-4  # a wrong fixed centre cannot fit exactly


def test_bad_arguments_are_named():
    cam = eucm_camera()
    with pytest.raises(ValueError, match="unknown parameters"):
        fit(cam, UCM, n=100, gamma=1.0)
    with pytest.raises(ValueError, match="fixed"):
        fit(cam, UCM, n=100, fixed=("k",))
    with pytest.raises(ValueError, match="single camera"):
        fit(EUCM.stack([cam, cam]), UCM)
    with pytest.raises(ValueError, match="n must be"):
        fit(cam, UCM, n=3)
    with pytest.raises(ValueError, match="max_theta"):
        fit(cam, UCM, max_theta=-1.0)
    with pytest.raises(TypeError, match="target_model"):
        fit(cam, "ucm")
    with pytest.raises(ValueError, match="valid samples"):
        fit(cam, UCM, n=100, max_theta=1e-6)


def test_ocam_targets_refit_an_ocam_exactly_and_approximate_kb():
    ocam = OCam.from_json(ocam_calibration(), dtype=F64)
    # polynomial lengths follow the OCam source
    fitted, residual = fit(ocam, OCam, n=256, max_iter=30)
    assert residual < 1e-8
    for n in ("xc", "yc", "c", "d", "e"):
        torch.testing.assert_close(getattr(fitted, n), getattr(ocam, n), rtol=1e-7, atol=1e-9)
    # degree-12 monomial coefficients are ill-conditioned; the polynomials' values are recovered
    theta = torch.linspace(0, math.radians(90), 200, dtype=F64)
    rays = torch.stack([torch.sin(theta), 0.3 * torch.sin(theta), torch.cos(theta)], -1)
    torch.testing.assert_close(fitted.project(rays)[0], ocam.project(rays)[0], rtol=0, atol=1e-6)
    uv = torch.stack(
        [511.3 + torch.linspace(0, 450, 100, dtype=F64), torch.full((100,), 600.0, dtype=F64)], -1
    )
    torch.testing.assert_close(fitted.unproject(uv)[0], ocam.unproject(uv)[0], rtol=0, atol=1e-9)
    # radius is fixed (not a residual term): the sampled region, i.e. up to 1 degree inside the rim
    assert 480 < float(fitted.radius) < 512
    _, residual = fit(kb_camera(), OCam, n=256, max_iter=20)
    assert residual < math.radians(0.5)
