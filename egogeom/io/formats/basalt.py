"""basalt's calibration JSON (``calibration.json``) <-> egogeom cameras and camera-IMU poses.

basalt stores its calibration as a cereal archive: one object ``value0`` with, per camera in the
same order, ``T_imu_cam`` (``px py pz`` and the unit quaternion ``qx qy qz qw``: the camera's
pose in the IMU frame, ``p_imu = T_imu_cam p_cam``), ``intrinsics`` (``camera_type`` and a
named-parameter object) and ``resolution`` (``[width, height]``), plus IMU noise, biases and
vignetting, which are kept as they are when a file is rewritten. basalt projects as
``u = fx x' + cx`` in pixel coordinates without a half-pixel offset, as egogeom does, so the
parameters are taken as they are (unlike COLMAP's, see :mod:`~egogeom.io.formats.colmap`).

=====================  ==============================================  ======================
``camera_type``        ``intrinsics``                                  egogeom camera
=====================  ==============================================  ======================
``pinhole``            fx, fy, cx, cy                                  :class:`Pinhole`
``kb4``                fx, fy, cx, cy, k1, k2, k3, k4                  :class:`KannalaBrandt`
``ds``                 fx, fy, cx, cy, xi, alpha                       :class:`DoubleSphere`
``eucm``               fx, fy, cx, cy, alpha, beta                     :class:`EUCM`
``ucm``                fx, fy, cx, cy, alpha                           :class:`UCM`
``fov``                fx, fy, cx, cy, w                               :class:`FOV` (omega = w)
=====================  ==============================================  ======================

Other types (``bal``, ``pinhole-radtan8``) have no egogeom model and are refused by name.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egogeom import se3
from egogeom.atomic import atomic_write_text
from egogeom.cameras import EUCM, FOV, UCM, DoubleSphere, KannalaBrandt, Pinhole
from egogeom.cameras.base import CameraModel

__all__ = [
    "BasaltCalibration",
    "camera_from_basalt",
    "camera_to_basalt",
    "read_basalt_calibration",
    "write_basalt_calibration",
]

_TYPES: dict[str, tuple[type[CameraModel], tuple[str, ...]]] = {
    "pinhole": (Pinhole, ()),
    "kb4": (KannalaBrandt, ("k1", "k2", "k3", "k4")),
    "ds": (DoubleSphere, ("xi", "alpha")),
    "eucm": (EUCM, ("alpha", "beta")),
    "ucm": (UCM, ("alpha",)),
    "fov": (FOV, ("w",)),
}
_FOCAL = ("fx", "fy", "cx", "cy")


@dataclass(frozen=True)
class BasaltCalibration:
    """Cameras in file order, each one's ``(4, 4)`` pose in the IMU frame, and every other
    key of ``value0`` (IMU noise, biases, vignetting, ...) as read."""

    cameras: list[CameraModel]
    T_imu_cam: list[np.ndarray]
    extra: dict[str, Any] = field(default_factory=dict)

    def T_cam0_cam(self, index: int) -> np.ndarray:
        """``(4, 4)`` pose of camera ``index`` in camera 0's frame."""
        return np.linalg.inv(self.T_imu_cam[0]) @ self.T_imu_cam[index]


def camera_from_basalt(
    entry: Mapping[str, Any],
    resolution: Sequence[Any],
    where: str = "camera",
    dtype: torch.dtype | None = None,
) -> CameraModel:
    """One ``intrinsics`` entry (``camera_type``, ``intrinsics``) and its ``[width, height]``."""
    if not isinstance(entry, Mapping) or "camera_type" not in entry or "intrinsics" not in entry:
        raise ValueError(f"{where}: expected an object with 'camera_type' and 'intrinsics'")
    kind = str(entry["camera_type"])
    if kind not in _TYPES:
        raise ValueError(
            f"{where}: camera_type {kind!r} has no egogeom model (supported: {sorted(_TYPES)})"
        )
    params = entry["intrinsics"]
    cls, extra = _TYPES[kind]
    names = _FOCAL + extra
    if not isinstance(params, Mapping):
        raise ValueError(f"{where}: intrinsics must be an object of named parameters")
    missing = [n for n in names if n not in params]
    if missing:
        raise ValueError(f"{where}: {kind} needs {list(names)}, missing {missing}")
    try:
        values = [float(params[n]) for n in names]
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: parameters must be numbers") from err
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{where}: parameters must be finite, got {values}")
    if (
        not isinstance(resolution, Sequence)
        or len(resolution) != 2
        or not all(isinstance(r, int) and not isinstance(r, bool) and r > 0 for r in resolution)
    ):
        raise ValueError(f"{where}: resolution must be [width, height] positive integers")
    W, H = int(resolution[0]), int(resolution[1])
    dt = dtype or torch.get_default_dtype()
    t = [torch.tensor(v, dtype=dt) for v in values]
    fx, fy, cx, cy = t[:4]
    if cls is KannalaBrandt:
        K = torch.stack([torch.stack([fx, 0 * fx, cx]), torch.stack([0 * fx, fy, cy])])
        K = torch.cat([K, torch.tensor([[0.0, 0.0, 1.0]], dtype=dt)])
        return KannalaBrandt.from_K_d(K, torch.stack(t[4:]), W, H)
    if cls is DoubleSphere:
        return DoubleSphere(fx, fy, cx, cy, xi=t[4], alpha=t[5], width=W, height=H)
    if cls is EUCM:
        return EUCM(fx, fy, cx, cy, alpha=t[4], beta=t[5], width=W, height=H)
    if cls is UCM:
        return UCM(fx, fy, cx, cy, alpha=t[4], width=W, height=H)
    if cls is FOV:
        return FOV(fx, fy, cx, cy, omega=t[4], width=W, height=H)
    return Pinhole(fx, fy, cx, cy, width=W, height=H)


def camera_to_basalt(camera: CameraModel) -> tuple[dict[str, Any], list[int]]:
    """An unbatched egogeom camera -> ``(intrinsics entry, [width, height])``."""
    if not isinstance(camera, CameraModel) or tuple(camera.batch_shape) != ():
        raise ValueError("camera: expected one unbatched egogeom camera")
    kind = next((k for k, (cls, _) in _TYPES.items() if type(camera) is cls), None)
    if kind is None:
        raise ValueError(f"camera: basalt has no camera_type for {type(camera).__name__}")
    prm = {n: t.detach().double() for n, t in camera.params().items()}
    if kind == "kb4" and float(prm["skew"]) != 0.0:
        raise ValueError("camera: basalt's kb4 has no skew")
    out = {n: float(prm[n]) for n in _FOCAL}
    if kind == "kb4":
        out.update({f"k{i + 1}": float(v) for i, v in enumerate(prm["k"].tolist())})
    elif kind == "fov":
        if float(prm["theta_limit"]) < math.pi:
            raise ValueError("camera: basalt's fov has no theta_limit")
        out["w"] = float(prm["omega"])
    else:
        out.update({n: float(prm[n]) for n in _TYPES[kind][1]})
    return {"camera_type": kind, "intrinsics": out}, [int(camera.width), int(camera.height)]


def _pose(where: str, p: Any) -> np.ndarray:
    keys = ("px", "py", "pz", "qx", "qy", "qz", "qw")
    if not isinstance(p, Mapping) or any(k not in p for k in keys):
        raise ValueError(f"{where}: T_imu_cam needs {list(keys)}")
    try:
        v = [float(p[k]) for k in keys]
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: T_imu_cam values must be numbers") from err
    q = np.array([v[6], v[3], v[4], v[5]])  # (w, x, y, z)
    n = float(np.linalg.norm(q))
    if not all(math.isfinite(x) for x in v) or abs(n - 1.0) > 1e-6:
        raise ValueError(f"{where}: T_imu_cam must be finite with a unit quaternion (|q| = {n})")
    T = np.eye(4)
    T[:3, :3] = se3.quaternion_to_matrix(torch.from_numpy(q / n)).numpy()
    T[:3, 3] = v[:3]
    return T


def _pose_json(T: np.ndarray) -> dict[str, float]:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not bool(se3.is_rigid(torch.from_numpy(T), 1e-6)):
        raise ValueError("T_imu_cam: expected rigid (4, 4) transforms")
    w, x, y, z = se3.matrix_to_quaternion(torch.from_numpy(T[:3, :3])).tolist()
    return {
        "px": float(T[0, 3]), "py": float(T[1, 3]), "pz": float(T[2, 3]),
        "qx": x, "qy": y, "qz": z, "qw": w,
    }  # fmt: skip


def read_basalt_calibration(
    path: Path | str, dtype: torch.dtype | None = None
) -> BasaltCalibration:
    """Reads a basalt ``calibration.json`` (errors name the file and the camera)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: cannot read calibration JSON: {err}") from err
    root = data.get("value0") if isinstance(data, dict) else None
    if not isinstance(root, dict):
        raise ValueError(f"{path}: expected an object with 'value0' (basalt's cereal archive)")
    missing = [k for k in ("intrinsics", "resolution", "T_imu_cam") if k not in root]
    if missing:
        raise ValueError(f"{path}: value0 misses {missing}")
    intr, res, poses = root["intrinsics"], root["resolution"], root["T_imu_cam"]
    if not all(isinstance(x, list) for x in (intr, res, poses)) or not (
        len(intr) == len(res) == len(poses) > 0
    ):
        raise ValueError(
            f"{path}: intrinsics, resolution and T_imu_cam must be lists of one entry per camera"
        )
    cams = [
        camera_from_basalt(e, r, f"{path}: camera {i}", dtype)
        for i, (e, r) in enumerate(zip(intr, res, strict=True))
    ]
    T = [_pose(f"{path}: camera {i}", p) for i, p in enumerate(poses)]
    extra = {k: v for k, v in root.items() if k not in ("intrinsics", "resolution", "T_imu_cam")}
    return BasaltCalibration(cams, T, extra)


def write_basalt_calibration(
    path: Path | str,
    cameras: Sequence[CameraModel],
    T_imu_cam: Sequence[np.ndarray],
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Writes a basalt ``calibration.json`` atomically; ``extra`` holds the other keys of
    ``value0`` (e.g. :attr:`BasaltCalibration.extra` of a file read before)."""
    if len(cameras) != len(T_imu_cam) or not cameras:
        raise ValueError("cameras, T_imu_cam: expected one pose per camera (at least one)")
    entries = [camera_to_basalt(c) for c in cameras]
    value0 = {
        "T_imu_cam": [_pose_json(T) for T in T_imu_cam],
        "intrinsics": [e for e, _ in entries],
        "resolution": [r for _, r in entries],
        **dict(extra or {}),
    }
    return atomic_write_text(path, json.dumps({"value0": value0}, indent=4) + "\n")
