"""OpenCV ``cv::FileStorage`` calibration files (YAML or JSON) <-> the fisheye (KB) camera.

``cv2.fisheye.calibrate`` gives a camera matrix ``K`` and four coefficients ``D = k1..k4``; the
usual way to keep them is a FileStorage file with ``camera_matrix`` (a 3 x 3 ``opencv-matrix``),
``distortion_coefficients`` (four values) and ``image_width`` / ``image_height``. Both of
FileStorage's text forms are read: YAML (``%YAML`` header, ``!!opencv-matrix`` tags) and JSON
(``type_id: opencv-matrix`` objects). The names ``K``, ``D``, ``cameraMatrix``,
``distCoeffs``, ``dist_coeffs`` and ``image_size`` / ``imageSize`` ``[w, h]`` are accepted too.
OpenCV puts pixel centres at integers, like egogeom, so the parameters are taken as they are.
Five or more coefficients are the radial-tangential pinhole model, which egogeom does not have:
refused, not approximated.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egogeom.atomic import atomic_write_text
from egogeom.cameras import KannalaBrandt

__all__ = ["read_opencv_fisheye", "write_opencv_fisheye"]

_K_KEYS = ("camera_matrix", "K", "cameraMatrix")
_D_KEYS = ("distortion_coefficients", "D", "distCoeffs", "dist_coeffs")


def _yaml_load(text: str) -> Any:
    import yaml

    class _Loader(yaml.SafeLoader):
        pass

    def matrix(loader: Any, node: Any) -> dict[str, Any]:
        return {"type_id": "opencv-matrix", **loader.construct_mapping(node, deep=True)}

    _Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", matrix)
    _Loader.add_constructor("tag:yaml.org,2002:opencv-nd-matrix", matrix)
    lines = text.splitlines()
    if lines and lines[0].startswith("%YAML"):  # FileStorage's "%YAML:1.0" is not YAML syntax
        lines = lines[1:]
    return yaml.load("\n".join(lines), Loader=_Loader)  # noqa: S506 - SafeLoader subclass


def _matrix(where: str, value: Any) -> np.ndarray:
    if isinstance(value, dict) and "data" in value:
        data = np.asarray(value["data"], dtype=np.float64)
        if "rows" in value and "cols" in value:
            return data.reshape(int(value["rows"]), int(value["cols"]))
        return data.reshape(value.get("sizes", [data.size]))
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: expected a matrix, got {value!r}") from err


def _first(data: dict[str, Any], keys: tuple[str, ...], where: str) -> Any:
    for k in keys:
        if k in data:
            return data[k]
    raise ValueError(f"{where}: none of the keys {list(keys)}")


def read_opencv_fisheye(path: Path | str, dtype: torch.dtype | None = None) -> KannalaBrandt:
    """Reads a FileStorage YAML or JSON fisheye calibration (module docstring)."""
    path = Path(path)
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix == ".json" else _yaml_load(text)
    except OSError as err:
        raise ValueError(f"{path}: cannot read: {err}") from err
    except Exception as err:  # yaml.YAMLError or json.JSONDecodeError: a malformed file
        raise ValueError(f"{path}: cannot parse: {err}") from err
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of named values")
    K = _matrix(f"{path}: camera matrix", _first(data, _K_KEYS, str(path)))
    D = _matrix(f"{path}: distortion", _first(data, _D_KEYS, str(path))).reshape(-1)
    if K.shape != (3, 3) or not np.isfinite(K).all() or not np.isfinite(D).all():
        raise ValueError(f"{path}: camera matrix must be a finite 3 x 3, coefficients finite")
    if D.size != 4:
        raise ValueError(
            f"{path}: {D.size} distortion coefficients: the fisheye model has 4 (k1..k4); 5 or "
            "more are the radial-tangential pinhole model, which egogeom does not have"
        )
    if "image_width" in data and "image_height" in data:
        size = [data["image_width"], data["image_height"]]
    elif "image_size" in data or "imageSize" in data:
        size = list(
            _matrix(f"{path}: image size", data.get("image_size", data.get("imageSize"))).reshape(
                -1
            )
        )
    else:
        raise ValueError(f"{path}: no image size (image_width and image_height, or image_size)")
    if len(size) != 2 or not all(float(s).is_integer() and float(s) > 0 for s in size):
        raise ValueError(f"{path}: image size must be two positive integers, got {size}")
    dt = dtype or torch.get_default_dtype()
    if not math.isclose(K[2, 2], 1.0) or K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0:
        raise ValueError(f"{path}: camera matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
    return KannalaBrandt.from_K_d(
        torch.tensor(K, dtype=dt), torch.tensor(D, dtype=dt), int(size[0]), int(size[1])
    )


def write_opencv_fisheye(path: Path | str, camera: KannalaBrandt) -> Path:
    """Writes an unbatched :class:`KannalaBrandt` as a FileStorage YAML (or JSON, by suffix)
    that ``cv2.FileStorage`` reads back; atomically."""
    if not isinstance(camera, KannalaBrandt) or tuple(camera.batch_shape) != ():
        raise ValueError("camera: expected one unbatched KannalaBrandt camera")
    p = {n: t.detach().double() for n, t in camera.params().items()}
    K = [float(p["fx"]), float(p["skew"]), float(p["cx"]), 0.0, float(p["fy"]), float(p["cy"])]
    K += [0.0, 0.0, 1.0]
    D = [float(v) for v in p["k"].tolist()]
    path = Path(path)
    if path.suffix == ".json":
        doc = {
            "camera_matrix": {
                "type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d", "data": K,
            },
            "distortion_coefficients": {
                "type_id": "opencv-matrix", "rows": 1, "cols": 4, "dt": "d", "data": D,
            },
            "image_width": int(camera.width),
            "image_height": int(camera.height),
        }  # fmt: skip
        return atomic_write_text(path, json.dumps(doc, indent=4) + "\n")

    def block(name: str, rows: int, cols: int, data: list[float]) -> str:
        values = ", ".join(repr(v) for v in data)
        return (
            f"{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n"
            f"   data: [ {values} ]\n"
        )

    text = "%YAML:1.0\n---\n" + block("camera_matrix", 3, 3, K)
    text += block("distortion_coefficients", 1, 4, D)
    text += f"image_width: {int(camera.width)}\nimage_height: {int(camera.height)}\n"
    return atomic_write_text(path, text)
