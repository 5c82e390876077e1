"""COLMAP cameras.txt / cameras.bin <-> egogeom cameras, pinned against pycolmap where it exists."""

from __future__ import annotations

import struct

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from egogeom.cameras import EUCM, DoubleSphere, Fisheye624, KannalaBrandt, Pinhole, ThinPrismFisheye
from egogeom.io.formats import (
    ColmapCamera,
    camera_from_colmap,
    camera_to_colmap,
    read_colmap_cameras,
    write_colmap_cameras,
)
from tests.colmap_reference import assert_matches_pycolmap

F64 = torch.float64
W, H = 640, 480

# model -> parameters (COLMAP's order and corner convention); every term egogeom can represent
EXACT = {
    "SIMPLE_PINHOLE": (300.0, 320.0, 240.0),
    "PINHOLE": (300.0, 310.0, 321.5, 238.0),
    "SIMPLE_RADIAL": (300.0, 320.0, 240.0, 0.0),
    "OPENCV_FISHEYE": (190.0, 192.0, 321.0, 241.0, 0.02, -0.004, 5e-4, -4e-5),
    "SIMPLE_RADIAL_FISHEYE": (190.0, 320.0, 240.0, 0.03),
    "FOV": (250.0, 252.0, 320.5, 240.5, 0.9),
    "RADIAL_FISHEYE": (190.0, 320.0, 240.0, 0.03, -0.002),
    "THIN_PRISM_FISHEYE": (
        (190.0, 191.0, 320.0, 240.0, 0.02, -0.004, 2e-3, -3e-3, 5e-4, -4e-5) + (1.5e-3, -2.5e-3)
    ),
    "RAD_TAN_THIN_PRISM_FISHEYE": (
        (190.0, 191.0, 320.0, 240.0, 0.02, -0.004, 5e-4, -4e-5, 2e-6, -1e-7)
        + (1e-4, -2e-4, 3e-4, -1e-5, -2e-4, 2e-5)
    ),
    "SIMPLE_FISHEYE": (190.0, 320.0, 240.0),
    "FISHEYE": (190.0, 193.0, 320.0, 242.0),
    "EUCM": (250.0, 251.0, 320.0, 240.0, 0.6, 1.1),
}


def _rays(max_deg: float, n: int = 400, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(0.0, max_deg, n))
    ph = rng.uniform(-np.pi, np.pi, n)
    d = rng.uniform(0.3, 5.0, n)[:, None]
    return d * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)


@pytest.mark.parametrize("model", sorted(EXACT))
def test_projection_matches_pycolmap_inside_its_valid_range(model):
    pycolmap = pytest.importorskip("pycolmap")
    params = EXACT[model]
    ref = pycolmap.Camera(model=model, width=W, height=H, params=list(params))
    ours = camera_from_colmap(ColmapCamera(1, model, W, H, params), F64)
    # pinholes inside 60 degrees, fisheyes inside 85 (COLMAP's own fisheye maps stay monotonic)
    pts = _rays(60.0 if "PINHOLE" in model or model == "SIMPLE_RADIAL" else 85.0)
    assert_matches_pycolmap(ours, ref, pts, atol_uv=1e-6, atol_xy=1e-8)


def test_principal_point_moves_by_half_a_pixel_both_ways(tmp_path):
    # COLMAP's centred principal point (W/2, H/2) is egogeom's (W/2 - 0.5, H/2 - 0.5)
    cam = camera_from_colmap(ColmapCamera(3, "PINHOLE", W, H, (300.0, 300.0, W / 2, H / 2)), F64)
    assert float(cam.cx) == W / 2 - 0.5 and float(cam.cy) == H / 2 - 0.5
    back = camera_to_colmap(cam, 3)
    assert back.params == (300.0, 300.0, W / 2, H / 2)


finite = st.floats(-0.05, 0.05, allow_nan=False)


@given(
    st.lists(
        st.tuples(st.floats(50, 900), st.floats(50, 900), finite, finite), min_size=1, max_size=4
    )
)
@settings(max_examples=20, deadline=None)
def test_text_and_binary_round_trips(tmp_path_factory, entries):
    tmp = tmp_path_factory.mktemp("colmap")
    cams = {}
    for i, (fx, fy, k1, k2) in enumerate(entries, start=1):
        model, p = (
            ("OPENCV_FISHEYE", (fx, fy, 320.25, 240.5, k1, k2, 0.0, 1e-5))
            if i % 2
            else ("EUCM", (fx, fy, 320.0, 240.0, 0.5 + k1, 1.0 + k2))
        )
        cams[10 * i] = ColmapCamera(10 * i, model, W, H, p)
    for name in ("cameras.txt", "cameras.bin"):
        write_colmap_cameras(tmp / name, cams)
        assert read_colmap_cameras(tmp / name) == cams


def test_write_then_read_egogeom_cameras_exactly(tmp_path):
    kb = KannalaBrandt.from_K_d(
        torch.tensor([[190.0, 0, 319.5], [0, 191.0, 239.0], [0, 0, 1]], dtype=F64),
        torch.tensor([0.02, -0.004, 5e-4, -4e-5], dtype=F64),
        W,
        H,
    )
    t = lambda *v: [torch.tensor(x, dtype=F64) for x in v]  # noqa: E731
    a, b = t(0.6, 1.1)
    eucm = EUCM(*t(250.0, 251.0, 319.5, 239.5), alpha=a, beta=b, width=W, height=H)
    pin = Pinhole(*t(300.0, 300.0, 319.5, 239.5), width=W, height=H)
    f624 = camera_from_colmap(
        ColmapCamera(4, "RAD_TAN_THIN_PRISM_FISHEYE", W, H, EXACT["RAD_TAN_THIN_PRISM_FISHEYE"]),
        F64,
    )
    assert isinstance(f624, Fisheye624)
    prism = camera_from_colmap(
        ColmapCamera(5, "THIN_PRISM_FISHEYE", W, H, EXACT["THIN_PRISM_FISHEYE"]), F64
    )
    assert isinstance(prism, ThinPrismFisheye)
    fov = camera_from_colmap(ColmapCamera(6, "FOV", W, H, EXACT["FOV"]), F64)
    models = (kb, eucm, pin, f624, prism, fov)
    cams = {i: camera_to_colmap(c, i) for i, c in enumerate(models, start=1)}
    write_colmap_cameras(tmp_path / "cameras.bin", cams)
    back = read_colmap_cameras(tmp_path / "cameras.bin")
    assert back[4].params == EXACT["RAD_TAN_THIN_PRISM_FISHEYE"]
    assert back[5].params == EXACT["THIN_PRISM_FISHEYE"]
    for i, c in enumerate(models, start=1):
        got = camera_from_colmap(back[i], F64)
        assert type(got) is type(c)
        for n, t in c.params().items():
            torch.testing.assert_close(got.params()[n], t, atol=1e-12, rtol=0)


def test_what_egogeom_cannot_represent_is_refused():
    with pytest.raises(ValueError, match="radial-tangential"):
        camera_from_colmap(ColmapCamera(1, "OPENCV", W, H, (300, 300, 320, 240, 0.1, 0, 0, 0)))
    with pytest.raises(ValueError, match="SIMPLE_DIVISION model has no egogeom model"):
        camera_from_colmap(ColmapCamera(1, "SIMPLE_DIVISION", W, H, (300, 320, 240, 0.1)))
    ds = DoubleSphere(200.0, 200.0, 320.0, 240.0, xi=-0.1, alpha=0.6, width=W, height=H)
    with pytest.raises(ValueError, match="fit a KannalaBrandt"):
        camera_to_colmap(ds)
    kb = KannalaBrandt(
        fx=190.0, fy=190.0, cx=320.0, cy=240.0, skew=1.0, k=[0.0] * 4, width=W, height=H
    )
    with pytest.raises(ValueError, match="skew"):
        camera_to_colmap(kb)


def test_bad_files_name_the_file_and_line(tmp_path):
    txt = tmp_path / "cameras.txt"
    txt.write_text("# comment\n1 PINHOLE 640 480 300 300 320\n")
    with pytest.raises(ValueError, match=r"cameras.txt:2: .*PINHOLE has 4 parameters, got 3"):
        read_colmap_cameras(txt)
    txt.write_text("1 NOT_A_MODEL 640 480 1 2 3\n")
    with pytest.raises(ValueError, match="unknown COLMAP model"):
        read_colmap_cameras(txt)
    txt.write_text("1 PINHOLE 640 480 300 300 320 240\n1 PINHOLE 640 480 300 300 320 240\n")
    with pytest.raises(ValueError, match="appears twice"):
        read_colmap_cameras(txt)
    txt.write_text("1 PINHOLE 640 480 300 nan 320 240\n")
    with pytest.raises(ValueError, match="finite"):
        read_colmap_cameras(txt)
    binf = tmp_path / "cameras.bin"
    good = struct.pack("<Q", 1) + struct.pack("<iiQQ", 1, 1, W, H) + struct.pack("<4d", 1, 1, 1, 1)
    binf.write_bytes(good[:-3])
    with pytest.raises(ValueError, match="truncated"):
        read_colmap_cameras(binf)
    binf.write_bytes(good + b"\0")
    with pytest.raises(ValueError, match="bytes after the last camera"):
        read_colmap_cameras(binf)
    binf.write_bytes(struct.pack("<Q", 1) + struct.pack("<iiQQ", 1, 99, W, H))
    with pytest.raises(ValueError, match="unknown COLMAP model id 99"):
        read_colmap_cameras(binf)
    with pytest.raises(ValueError, match="cannot read"):
        read_colmap_cameras(tmp_path / "missing.txt")
