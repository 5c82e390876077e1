"""basalt calibration.json <-> egogeom cameras and camera-IMU poses."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from egogeom.cameras import EUCM, FOV, UCM, DoubleSphere, KannalaBrandt, Pinhole
from egogeom.io.formats import read_basalt_calibration, write_basalt_calibration

F64 = torch.float64


def _t(*v):
    return [torch.tensor(x, dtype=F64) for x in v]


def _cameras():
    fx, fy, cx, cy = _t(420.5, 420.7, 469.5, 479.1)
    K = torch.tensor([[420.5, 0, 469.5], [0, 420.7, 479.1], [0, 0, 1]], dtype=F64)
    kb = KannalaBrandt.from_K_d(K, torch.tensor([0.19, 0.042, -0.23, 0.095], dtype=F64), 960, 960)
    xi, alpha, beta, a_ucm = _t(-0.18, 0.59, 1.05, 0.62)
    return [
        kb,
        DoubleSphere(fx, fy, cx, cy, xi=xi, alpha=alpha, width=960, height=960),
        EUCM(fx, fy, cx, cy, alpha=alpha, beta=beta, width=960, height=960),
        UCM(fx, fy, cx, cy, alpha=a_ucm, width=960, height=960),
        Pinhole(fx, fy, cx, cy, width=640, height=480),
        FOV(fx, fy, cx, cy, omega=torch.tensor(0.93, dtype=F64), width=960, height=960),
    ]


def _poses(n):
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, rng.normal(size=3) * 0.1
        out.append(T)
    return out


def test_every_supported_type_round_trips_with_its_pose_and_extras(tmp_path):
    cams = _cameras()
    poses = _poses(len(cams))
    extra = {"imu_update_rate": 1000.0, "vignette": [], "calib_accel_bias": [0.0] * 9}
    path = write_basalt_calibration(tmp_path / "calibration.json", cams, poses, extra)
    raw = json.loads(path.read_text())["value0"]
    kinds = [e["camera_type"] for e in raw["intrinsics"]]
    assert kinds == ["kb4", "ds", "eucm", "ucm", "pinhole", "fov"]
    assert raw["intrinsics"][5]["intrinsics"]["w"] == pytest.approx(0.93)
    assert raw["intrinsics"][0]["intrinsics"]["k3"] == pytest.approx(-0.23)
    back = read_basalt_calibration(path, dtype=F64)
    assert back.extra == extra
    for a, b in zip(cams, back.cameras, strict=True):
        assert type(a) is type(b) and (a.width, a.height) == (b.width, b.height)
        for n, t in a.params().items():
            torch.testing.assert_close(b.params()[n], t, atol=1e-12, rtol=0)
    for a, b in zip(poses, back.T_imu_cam, strict=True):
        np.testing.assert_allclose(b, a, atol=1e-12)
    np.testing.assert_allclose(back.T_cam0_cam(2), np.linalg.inv(poses[0]) @ poses[2], atol=1e-12)


def test_quaternion_is_hamilton_xyzw_and_the_pose_maps_camera_to_imu(tmp_path):
    s = math.sqrt(0.5)
    doc = {
        "value0": {
            "T_imu_cam": [{"px": 1.0, "py": 2.0, "pz": 3.0, "qx": 0, "qy": 0, "qz": s, "qw": s}],
            "intrinsics": [
                {"camera_type": "pinhole", "intrinsics": {"fx": 1, "fy": 1, "cx": 0, "cy": 0}}
            ],
            "resolution": [[4, 4]],
        }
    }
    path = tmp_path / "c.json"
    path.write_text(json.dumps(doc))
    T = read_basalt_calibration(path).T_imu_cam[0]
    # +90 degrees about z: the camera's x axis is the IMU's y axis
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(T @ [1.0, 0.0, 0.0, 1.0], [1.0, 3.0, 3.0, 1.0], atol=1e-12)


def test_bad_files_are_refused_with_the_camera_named(tmp_path):
    good = {
        "T_imu_cam": [{"px": 0, "py": 0, "pz": 0, "qx": 0, "qy": 0, "qz": 0, "qw": 1}],
        "intrinsics": [
            {"camera_type": "bal", "intrinsics": {"fx": 1, "fy": 1, "cx": 0, "cy": 0, "k1": 0.1}}
        ],
        "resolution": [[4, 4]],
    }
    path = tmp_path / "c.json"

    def check(value0, match):
        path.write_text(json.dumps({"value0": value0}))
        with pytest.raises(ValueError, match=match):
            read_basalt_calibration(path)

    check(good, "camera 0: camera_type 'bal' has no egogeom model")
    kb = {"camera_type": "kb4", "intrinsics": {"fx": 1, "fy": 1, "cx": 0, "cy": 0, "k1": 0}}
    check({**good, "intrinsics": [kb]}, r"missing \['k2', 'k3', 'k4'\]")
    pin = {"camera_type": "pinhole", "intrinsics": {"fx": 1, "fy": 1, "cx": 0, "cy": 0}}
    bad_q = [{"px": 0, "py": 0, "pz": 0, "qx": 0, "qy": 0, "qz": 0, "qw": 2}]
    check({**good, "intrinsics": [pin], "T_imu_cam": bad_q}, "unit quaternion")
    check({**good, "intrinsics": [pin, pin]}, "one entry per camera")
    check({**good, "intrinsics": [pin], "resolution": [[4.5, 4]]}, "resolution")
    path.write_text("{}")
    with pytest.raises(ValueError, match="value0"):
        read_basalt_calibration(path)
    with pytest.raises(ValueError, match="cannot read"):
        read_basalt_calibration(tmp_path / "missing.json")
    K = torch.tensor([[1.0, 0, 0], [0, 1, 0], [0, 0, 1]])
    skewed = KannalaBrandt(fx=1.0, fy=1.0, cx=0.0, cy=0.0, skew=0.5, k=[0.0] * 4, width=4, height=4)
    with pytest.raises(ValueError, match="skew"):
        write_basalt_calibration(tmp_path / "w.json", [skewed], [np.eye(4)])
    with pytest.raises(ValueError, match="one pose per camera"):
        write_basalt_calibration(
            tmp_path / "w.json", [KannalaBrandt.from_K_d(K, torch.zeros(4), 4, 4)], []
        )
