"""One entry point for calibration files: :func:`load_cameras` picks the format from the file."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from egogeom.cameras import OCam
from egogeom.cameras.base import CameraModel
from egogeom.io.formats.basalt import read_basalt_calibration
from egogeom.io.formats.colmap import camera_from_colmap, read_colmap_cameras
from egogeom.io.formats.kalibr import read_kalibr_camchain
from egogeom.io.formats.ocamcalib import read_ocamcalib_txt
from egogeom.io.formats.opencv import read_opencv_fisheye

__all__ = ["load_cameras"]


def _format(path: Path) -> str:
    if path.suffix == ".bin":
        return "colmap"
    text = path.read_text(errors="replace")  # read once: sniffed here, parsed below for JSON
    head = text[:4096]
    if path.suffix in (".yaml", ".yml"):
        # OpenCV FileStorage: a "%YAML" directive line and opencv-matrix tags; else Kalibr
        fs = head.startswith("%YAML") or "opencv-matrix" in head
        return "opencv" if fs else "kalibr"
    if path.suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON: {err}") from err
        keys = set(data) if isinstance(data, dict) else set()
        if "value0" in keys:
            return "basalt"
        if "polynomialC2W" in keys:
            return "ocam-json"
        if keys & {"camera_matrix", "K", "cameraMatrix"}:
            return "opencv"
        raise ValueError(
            f"{path}: a JSON file that is not basalt's calibration (value0), an OCam "
            "calibration (polynomialC2W) or an OpenCV one (camera_matrix)"
        )
    if "ocam_model" in head or "DIRECT mapping function" in head:
        return "ocamcalib"
    if path.suffix == ".txt":
        return "colmap"
    raise ValueError(
        f"{path}: unknown calibration format (Kalibr .yaml, basalt or OCam .json, COLMAP "
        "cameras.txt/.bin, OCamCalib calib_results.txt)"
    )


def load_cameras(path: Path | str, dtype: torch.dtype | None = None) -> dict[str, CameraModel]:
    """Every camera of a calibration file, by name, in the file's order.

    Formats (by suffix, then content): Kalibr ``camchain.yaml`` (names ``cam0``, ...), an
    OpenCV FileStorage fisheye calibration (YAML or JSON, ``cam0``), basalt
    ``calibration.json`` (``cam0``, ...), an OCam JSON of SceneEgo / EgoWholeBody / UnrealEgo
    (``cam0``), COLMAP ``cameras.txt`` / ``cameras.bin`` (the camera ids as strings) and the
    OCamCalib toolbox's ``calib_results.txt`` (``cam0``). For poses and the formats' other
    contents use the format's own reader (:mod:`egogeom.io.formats`).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such calibration file")
    kind = _format(path)
    if kind == "kalibr":
        return dict(read_kalibr_camchain(path, dtype).cameras)
    if kind == "basalt":
        cams = read_basalt_calibration(path, dtype).cameras
        return {f"cam{i}": c for i, c in enumerate(cams)}
    if kind == "ocam-json":
        return {"cam0": OCam.from_json(path, dtype)}
    if kind == "opencv":
        return {"cam0": read_opencv_fisheye(path, dtype)}
    if kind == "ocamcalib":
        return {"cam0": read_ocamcalib_txt(path, dtype=dtype)}
    return {str(i): camera_from_colmap(c, dtype) for i, c in read_colmap_cameras(path).items()}
