"""Kalibr camera-chain YAML (``camchain.yaml``) <-> egogeom cameras and rig extrinsics.

A camchain holds one block per camera (``cam0``, ``cam1``, ...) with ``camera_model``,
``intrinsics``, ``distortion_model``, ``distortion_coeffs``, ``resolution: [width, height]`` and,
from the second camera on, ``T_cn_cnm1``: the 4 x 4 transform from the previous camera's frame to
this one's (``p_cn = T_cn_cnm1 @ p_cnm1``). Kalibr's parameter orders (its documentation):

=================  =========================  ==================  ===============================
camera_model       intrinsics                 distortion_model    egogeom camera
=================  =========================  ==================  ===============================
``pinhole``        ``[fu, fv, pu, pv]``       ``none``            :class:`Pinhole`
``pinhole``        ``[fu, fv, pu, pv]``       ``equidistant``     :class:`KannalaBrandt` (k1..k4)
``pinhole``        ``[fu, fv, pu, pv]``       ``fov``             :class:`FOV` (``[w]``)
``ds``             ``[xi, alpha, fu, fv, pu, pv]``  ``none``      :class:`DoubleSphere`
``eucm``           ``[alpha, beta, fu, fv, pu, pv]``  ``none``    :class:`EUCM`
``omni``           ``[xi, fu, fv, pu, pv]``   ``none``            :class:`UCM` (alpha form)
=================  =========================  ==================  ===============================

Kalibr's omni is Mei's unified model; egogeom's UCM is the same projection in the alpha form:
``alpha = xi / (1 + xi)`` and ``f_ucm = f / (1 + xi)``. Kalibr's ``fov`` distortion is
Devernay-Faugeras's, ``r_d = atan(2 r tan(w / 2)) / w``, egogeom's :class:`FOV` with
``omega = w``. Radial-tangential (``radtan``) distortion has no egogeom model: it is refused with
a clear error, never approximated.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egogeom import se3
from egogeom.atomic import atomic_write_bytes
from egogeom.cameras import EUCM, FOV, UCM, DoubleSphere, KannalaBrandt, Pinhole
from egogeom.cameras.base import CameraModel

__all__ = [
    "KalibrChain",
    "camera_from_kalibr",
    "camera_to_kalibr",
    "read_kalibr_camchain",
    "write_kalibr_camchain",
]

_EQUIDISTANT = ("equidistant", "equi")


@dataclass(frozen=True)
class KalibrChain:
    """A parsed camchain: cameras by name (file order) and each one's ``T_cn_cnm1``."""

    cameras: dict[str, CameraModel]
    #: ``(4, 4)`` float64 transform from the previous camera to this one (identity for ``cam0``).
    T_cn_cnm1: dict[str, np.ndarray]

    def T_cam0_cam(self, name: str) -> np.ndarray:
        """``(4, 4)`` pose of camera ``name`` in ``cam0``'s frame (``p_cam0 = T @ p_name``)."""
        names = list(self.cameras)
        if name not in names:
            raise KeyError(f"KalibrChain: no camera {name!r} (has {names})")
        T = np.eye(4)
        for n in names[1 : names.index(name) + 1]:
            T = T @ np.linalg.inv(self.T_cn_cnm1[n])
        return T


def _floats(where: str, key: str, value: Any, n: int | None = None) -> list[float]:
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise ValueError(f"{where}: {key} must be a list of numbers, got {value!r}")
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: {key} must be numbers, got {value!r}") from err
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{where}: {key} must be finite, got {out}")
    if n is not None and len(out) != n:
        raise ValueError(f"{where}: {key} needs {n} values, got {len(out)}")
    return out


def camera_from_kalibr(
    entry: Mapping[str, Any], where: str = "camera", dtype: torch.dtype | None = None
) -> CameraModel:
    """One camchain block (``camera_model``, ``intrinsics``, ...) -> the egogeom camera, its
    parameters in ``dtype`` (default: torch's default dtype)."""
    if not isinstance(entry, Mapping):
        raise ValueError(f"{where}: expected a mapping, got {type(entry).__name__}")
    missing = [k for k in ("camera_model", "intrinsics", "resolution") if k not in entry]
    if missing:
        raise ValueError(f"{where}: missing keys {missing}")
    model = str(entry["camera_model"]).lower()
    dist = str(entry.get("distortion_model", "none")).lower()
    coeffs = _floats(where, "distortion_coeffs", entry.get("distortion_coeffs", []))
    res = _floats(where, "resolution", entry["resolution"], 2)
    if not all(r.is_integer() and r > 0 for r in res):
        raise ValueError(f"{where}: resolution must be two positive integers, got {res}")
    W, H = int(res[0]), int(res[1])
    sizes = {"pinhole": 4, "omni": 5, "ds": 6, "eucm": 6}
    if model not in sizes:
        raise ValueError(f"{where}: camera_model {model!r} is not one of {sorted(sizes)}")
    dt = dtype or torch.get_default_dtype()
    p = [
        torch.tensor(v, dtype=dt)
        for v in _floats(where, "intrinsics", entry["intrinsics"], sizes[model])
    ]
    if dist in _EQUIDISTANT and model == "pinhole":
        k = _floats(where, "distortion_coeffs", coeffs, 4)
        K = torch.tensor([[p[0], 0.0, p[2]], [0.0, p[1], p[3]], [0.0, 0.0, 1.0]], dtype=dt)
        return KannalaBrandt.from_K_d(K, torch.tensor(k, dtype=dt), W, H)
    if dist == "fov" and model == "pinhole":
        (w,) = _floats(where, "distortion_coeffs", coeffs, 1)
        return FOV(p[0], p[1], p[2], p[3], omega=torch.tensor(w, dtype=dt), width=W, height=H)
    if dist != "none" or any(c != 0.0 for c in coeffs):
        raise ValueError(
            f"{where}: camera_model {model!r} with distortion_model {dist!r} has no egogeom "
            "model (supported: pinhole with none, equidistant or fov; ds, eucm, omni with none)"
        )
    if model == "pinhole":
        return Pinhole(p[0], p[1], p[2], p[3], width=W, height=H)
    if model == "ds":
        xi, alpha, fx, fy, cx, cy = p
        return DoubleSphere(fx, fy, cx, cy, xi=xi, alpha=alpha, width=W, height=H)
    if model == "eucm":
        alpha, beta, fx, fy, cx, cy = p
        return EUCM(fx, fy, cx, cy, alpha=alpha, beta=beta, width=W, height=H)
    xi, fx, fy, cx, cy = p
    if xi < 0:
        raise ValueError(f"{where}: omni xi must be >= 0, got {float(xi)}")
    s = 1.0 / (1.0 + xi)
    return UCM(fx * s, fy * s, cx, cy, alpha=xi * s, width=W, height=H)


def camera_to_kalibr(camera: CameraModel) -> dict[str, Any]:
    """An unbatched egogeom camera -> a camchain block (without ``T_cn_cnm1``)."""
    if not isinstance(camera, CameraModel) or tuple(camera.batch_shape) != ():
        raise ValueError("camera: expected one unbatched egogeom camera")
    if not isinstance(camera, (Pinhole, KannalaBrandt, FOV, DoubleSphere, EUCM, UCM)):
        raise ValueError(f"camera: Kalibr has no model for {type(camera).__name__}")
    prm = camera.params()
    c = {n: float(t) for n, t in prm.items() if t.ndim == 0}  # scalars; KB's k is a vector
    res = [int(camera.width), int(camera.height)]
    f = [c["fx"], c["fy"], c["cx"], c["cy"]]
    if isinstance(camera, KannalaBrandt):
        if abs(c.get("skew", 0.0)) > 0:
            raise ValueError("camera: Kalibr's pinhole-equi has no skew")
        k = [float(v) for v in prm["k"].detach().double().tolist()]
        return _block("pinhole", f, "equidistant", k, res)
    if isinstance(camera, FOV):
        if float(camera.theta_limit) < math.pi:
            raise ValueError("camera: Kalibr's pinhole-fov has no theta_limit")
        return _block("pinhole", f, "fov", [c["omega"]], res)
    if isinstance(camera, DoubleSphere):
        return _block("ds", [c["xi"], c["alpha"], *f], "none", [], res)
    if isinstance(camera, EUCM):
        return _block("eucm", [c["alpha"], c["beta"], *f], "none", [], res)
    if isinstance(camera, UCM):
        a = c["alpha"]
        if not a < 1.0:
            raise ValueError("camera: a UCM with alpha = 1 has no finite Kalibr omni xi")
        xi = a / (1.0 - a)
        g = 1.0 + xi
        return _block("omni", [xi, c["fx"] * g, c["fy"] * g, c["cx"], c["cy"]], "none", [], res)
    return _block("pinhole", f, "none", [], res)


def _block(
    model: str, intrinsics: list[float], dist: str, coeffs: list[float], res: list[int]
) -> dict[str, Any]:
    return {
        "camera_model": model,
        "intrinsics": [float(v) for v in intrinsics],
        "distortion_model": dist,
        "distortion_coeffs": [float(v) for v in coeffs],
        "resolution": res,
    }


def _yaml() -> Any:
    try:
        import yaml
    except ImportError as err:  # pragma: no cover - pyyaml is a dependency
        raise ImportError("reading Kalibr files needs PyYAML: pip install pyyaml") from err
    return yaml


def _rigid(where: str, value: Any) -> np.ndarray:
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: T_cn_cnm1 must be a 4 x 4 matrix of numbers") from err
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"{where}: T_cn_cnm1 must be a finite 4 x 4 matrix, got shape {T.shape}")
    if not bool(se3.is_rigid(torch.from_numpy(T), 1e-6)):
        raise ValueError(f"{where}: T_cn_cnm1 is not a rigid transform")
    return T


def read_kalibr_camchain(path: Path | str, dtype: torch.dtype | None = None) -> KalibrChain:
    """Reads a Kalibr ``camchain.yaml`` (errors name the file and the camera); camera
    parameters in ``dtype`` (default: torch's default dtype)."""
    path = Path(path)
    try:
        data = _yaml().safe_load(path.read_text())
    except OSError as err:
        raise ValueError(f"{path}: cannot read: {err}") from err
    except Exception as err:  # yaml.YAMLError and friends
        raise ValueError(f"{path}: not valid YAML: {err}") from err
    if not isinstance(data, Mapping) or not data:
        raise ValueError(f"{path}: expected camera blocks cam0, cam1, ...")
    names = sorted(
        (k for k in data if isinstance(k, str) and k.startswith("cam") and k[3:].isdigit()),
        key=lambda k: int(k[3:]),
    )
    if not names or names != [f"cam{i}" for i in range(len(names))]:
        raise ValueError(f"{path}: camera blocks must be cam0, cam1, ... in order, got {names}")
    cams: dict[str, CameraModel] = {}
    rel: dict[str, np.ndarray] = {}
    for i, name in enumerate(names):
        where = f"{path}: {name}"
        cams[name] = camera_from_kalibr(data[name], where, dtype)
        if i == 0:
            rel[name] = np.eye(4)
        elif "T_cn_cnm1" not in data[name]:
            raise ValueError(f"{where}: missing T_cn_cnm1 (the transform from cam{i - 1})")
        else:
            rel[name] = _rigid(where, data[name]["T_cn_cnm1"])
    return KalibrChain(cams, rel)


def write_kalibr_camchain(
    path: Path | str, cameras: Sequence[CameraModel], T_cn_cnm1: Sequence[Any] | None = None
) -> Path:
    """Writes ``cameras`` as ``cam0``, ``cam1``, ... (atomically); ``T_cn_cnm1[i]`` (4 x 4) is
    the transform from camera i to camera i + 1 (``len(cameras) - 1`` of them)."""
    cams = list(cameras)
    rels = [] if T_cn_cnm1 is None else list(T_cn_cnm1)
    if not cams:
        raise ValueError("cameras: expected at least one camera")
    if len(rels) != len(cams) - 1:
        raise ValueError(f"T_cn_cnm1: expected {len(cams) - 1} transforms, got {len(rels)}")
    doc: dict[str, Any] = {}
    for i, cam in enumerate(cams):
        block = camera_to_kalibr(cam)
        if i > 0:
            block["T_cn_cnm1"] = _rigid(f"cam{i}", rels[i - 1]).tolist()
        doc[f"cam{i}"] = block
    text = _yaml().safe_dump(doc, sort_keys=False, default_flow_style=None)
    path = Path(path)
    atomic_write_bytes(path, text.encode())
    return path
