"""COLMAP camera files (``cameras.txt``, ``cameras.bin``) <-> egogeom cameras.

``cameras.txt`` holds one camera per line, ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`` (``#``
starts a comment); ``cameras.bin`` (little-endian) a ``uint64`` count, then per camera ``int32``
id, ``int32`` model id, ``uint64`` width and height and the parameters as ``float64``.

**Pixel convention.** COLMAP puts the image's top-left *corner* at (0, 0), so the centre of the
top-left pixel is (0.5, 0.5); egogeom, like OpenCV, puts pixel centres at integers. Reading
subtracts 0.5 from the principal point, writing adds it back; focal lengths and distortion
coefficients are the same in both.

==============================  ======  ==============================  ========================
COLMAP model                    id      parameters                      egogeom camera
==============================  ======  ==============================  ========================
``SIMPLE_PINHOLE``              0       f, cx, cy                       :class:`Pinhole`
``PINHOLE``                     1       fx, fy, cx, cy                  :class:`Pinhole`
``OPENCV_FISHEYE``              5       fx, fy, cx, cy, k1..k4          :class:`KannalaBrandt`
``FOV``                         7       fx, fy, cx, cy, omega           :class:`FOV`
``SIMPLE_RADIAL_FISHEYE``       8       f, cx, cy, k                    KB, k = (k, 0, 0, 0)
``RADIAL_FISHEYE``              9       f, cx, cy, k1, k2               KB, k = (k1, k2, 0, 0)
``THIN_PRISM_FISHEYE``          10      fx, fy, cx, cy, k1, k2, p1,     :class:`ThinPrismFisheye`
                                        p2, k3, k4, sx1, sy1
``RAD_TAN_THIN_PRISM_FISHEYE``  11      fx, fy, cx, cy, k0..k5, p0,     :class:`Fisheye624`
                                        p1, s0..s3
``SIMPLE_FISHEYE``              14      f, cx, cy                       KB, k = 0 (equidistant)
``FISHEYE``                     15      fx, fy, cx, cy                  KB, k = 0 (equidistant)
``EUCM``                        16      fx, fy, cx, cy, alpha, beta     :class:`EUCM`
==============================  ======  ==============================  ========================

The radial(-tangential) pinhole models (``SIMPLE_RADIAL``, ``RADIAL``, ``OPENCV``,
``FULL_OPENCV``) are read as :class:`Pinhole` when all their distortion terms are 0 and refused
otherwise, as are the division models and ``EQUIRECTANGULAR``: egogeom has no such
model, and an approximation would be silently wrong. Writing supports :class:`Pinhole`
(``PINHOLE``), :class:`KannalaBrandt` without skew (``OPENCV_FISHEYE``), :class:`Fisheye624`
(``RAD_TAN_THIN_PRISM_FISHEYE``), :class:`ThinPrismFisheye` (``THIN_PRISM_FISHEYE``),
:class:`FOV` and :class:`EUCM`;
convert other models with :func:`egogeom.cameras.fit` first.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import torch

from egogeom.atomic import atomic_write_bytes, atomic_write_text
from egogeom.cameras import EUCM, FOV, Fisheye624, KannalaBrandt, Pinhole, ThinPrismFisheye
from egogeom.cameras.base import CameraModel

__all__ = [
    "COLMAP_MODELS",
    "ColmapCamera",
    "camera_from_colmap",
    "camera_to_colmap",
    "read_colmap_cameras",
    "write_colmap_cameras",
]

#: model name -> (model id, number of parameters), as COLMAP defines them.
COLMAP_MODELS: dict[str, tuple[int, int]] = {
    "SIMPLE_PINHOLE": (0, 3),
    "PINHOLE": (1, 4),
    "SIMPLE_RADIAL": (2, 4),
    "RADIAL": (3, 5),
    "OPENCV": (4, 8),
    "OPENCV_FISHEYE": (5, 8),
    "FULL_OPENCV": (6, 12),
    "FOV": (7, 5),
    "SIMPLE_RADIAL_FISHEYE": (8, 4),
    "RADIAL_FISHEYE": (9, 5),
    "THIN_PRISM_FISHEYE": (10, 12),
    "RAD_TAN_THIN_PRISM_FISHEYE": (11, 16),
    "SIMPLE_DIVISION": (12, 4),
    "DIVISION": (13, 5),
    "SIMPLE_FISHEYE": (14, 3),
    "FISHEYE": (15, 4),
    "EUCM": (16, 6),
    "EQUIRECTANGULAR": (17, 2),
}
_BY_ID = {mid: name for name, (mid, _) in COLMAP_MODELS.items()}
# per model: indices of (fx, fy, cx, cy) (fx = fy for one focal length) and of the KB k1..k4
_FOCAL = {n: (0, 0, 1, 2) for n in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL")}
_FOCAL.update({n: (0, 0, 1, 2) for n in ("SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE")})
_FOCAL.update({"SIMPLE_FISHEYE": (0, 0, 1, 2)})
# indices of KB k1..k4 (None: 0)
_KB: dict[str, tuple[int | None, ...]] = {
    "OPENCV_FISHEYE": (4, 5, 6, 7),
    "SIMPLE_RADIAL_FISHEYE": (3, None, None, None),
    "RADIAL_FISHEYE": (3, 4, None, None),
    "SIMPLE_FISHEYE": (None, None, None, None),
    "FISHEYE": (None, None, None, None),
}
# THIN_PRISM_FISHEYE's parameter indices of k1..k4, (p1, p2), (sx1, sy1)
_THIN_PRISM = ((4, 5, 8, 9), (6, 7), (10, 11))
_PINHOLE_DISTORTED = {"SIMPLE_RADIAL": (3,), "RADIAL": (3, 4), "OPENCV": (4, 5, 6, 7)}
_PINHOLE_DISTORTED["FULL_OPENCV"] = tuple(range(4, 12))


@dataclass(frozen=True)
class ColmapCamera:
    """One camera as COLMAP stores it (principal point in COLMAP's corner convention)."""

    camera_id: int
    model: str
    width: int
    height: int
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        where = f"camera {self.camera_id}"
        if self.model not in COLMAP_MODELS:
            raise ValueError(f"{where}: unknown COLMAP model {self.model!r}")
        n = COLMAP_MODELS[self.model][1]
        if len(self.params) != n:
            raise ValueError(f"{where}: {self.model} has {n} parameters, got {len(self.params)}")
        if not all(math.isfinite(p) for p in self.params):
            raise ValueError(f"{where}: parameters must be finite, got {list(self.params)}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"{where}: width and height must be positive")


def _tensors(dtype: torch.dtype, *values: float) -> list[torch.Tensor]:
    # straight into the target dtype: a detour through float32 would round 0.6 to 0.60000002
    return [torch.tensor(v, dtype=dtype) for v in values]


def camera_from_colmap(cam: ColmapCamera, dtype: torch.dtype | None = None) -> CameraModel:
    """The egogeom camera of a COLMAP camera (table in the module docstring), in ``dtype``."""
    dt = dtype or torch.get_default_dtype()
    p, name, where = cam.params, cam.model, f"camera {cam.camera_id} ({cam.model})"
    ix = _FOCAL.get(name, (0, 1, 2, 3))
    fx, fy, cx, cy = (p[i] for i in ix)
    cx, cy = cx - 0.5, cy - 0.5  # corner convention -> pixel centres at integers
    W, H = cam.width, cam.height
    if name in ("SIMPLE_PINHOLE", "PINHOLE") or name in _PINHOLE_DISTORTED:
        nonzero = [i for i in _PINHOLE_DISTORTED.get(name, ()) if p[i] != 0.0]
        if nonzero:
            raise ValueError(
                f"{where}: radial-tangential distortion has no egogeom model (terms "
                f"{[p[i] for i in nonzero]}); a fisheye lens needs a fisheye model"
            )
        fx_, fy_, cx_, cy_ = _tensors(dt, fx, fy, cx, cy)
        return Pinhole(fx_, fy_, cx_, cy_, width=W, height=H)
    if name in _KB:
        k = torch.tensor([0.0 if i is None else p[i] for i in _KB[name]], dtype=dt)
        K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=dt)
        return KannalaBrandt.from_K_d(K, k, W, H)
    if name == "RAD_TAN_THIN_PRISM_FISHEYE":
        k, pt, sp = (torch.tensor(p[a:b], dtype=dt) for a, b in ((4, 10), (10, 12), (12, 16)))
        fx_, fy_, cx_, cy_ = _tensors(dt, fx, fy, cx, cy)
        return Fisheye624(fx=fx_, fy=fy_, cx=cx_, cy=cy_, k=k, p=pt, s=sp, width=W, height=H)
    if name == "THIN_PRISM_FISHEYE":
        k, pt, sp = (torch.tensor([p[i] for i in ix], dtype=dt) for ix in _THIN_PRISM)
        fx_, fy_, cx_, cy_ = _tensors(dt, fx, fy, cx, cy)
        return ThinPrismFisheye(fx=fx_, fy=fy_, cx=cx_, cy=cy_, k=k, p=pt, s=sp, width=W, height=H)
    if name == "FOV":
        fx_, fy_, cx_, cy_, omega = _tensors(dt, fx, fy, cx, cy, p[4])
        return FOV(fx_, fy_, cx_, cy_, omega=omega, width=W, height=H)
    if name == "EUCM":
        fx_, fy_, cx_, cy_, alpha, beta = _tensors(dt, fx, fy, cx, cy, p[4], p[5])
        return EUCM(fx_, fy_, cx_, cy_, alpha=alpha, beta=beta, width=W, height=H)
    raise ValueError(f"{where}: COLMAP's {name} model has no egogeom model")


def camera_to_colmap(camera: CameraModel, camera_id: int = 1) -> ColmapCamera:
    """An unbatched egogeom camera -> a COLMAP ``PINHOLE``, ``OPENCV_FISHEYE``,
    ``RAD_TAN_THIN_PRISM_FISHEYE`` (:class:`Fisheye624`), ``THIN_PRISM_FISHEYE``
    (:class:`ThinPrismFisheye`), ``FOV`` or ``EUCM``."""
    if not isinstance(camera, CameraModel) or tuple(camera.batch_shape) != ():
        raise ValueError("camera: expected one unbatched egogeom camera")
    prm = {n: t.detach().double() for n, t in camera.params().items()}
    f = [float(prm["fx"]), float(prm["fy"]), float(prm["cx"]) + 0.5, float(prm["cy"]) + 0.5]
    W, H = int(camera.width), int(camera.height)
    if isinstance(camera, KannalaBrandt):
        if float(prm["skew"]) != 0.0:
            raise ValueError("camera: COLMAP's OPENCV_FISHEYE has no skew")
        k = [float(v) for v in prm["k"].tolist()]
        return ColmapCamera(camera_id, "OPENCV_FISHEYE", W, H, (*f, *k))
    if isinstance(camera, Fisheye624):
        extra = [float(v) for n in ("k", "p", "s") for v in prm[n].tolist()]
        return ColmapCamera(camera_id, "RAD_TAN_THIN_PRISM_FISHEYE", W, H, (*f, *extra))
    if isinstance(camera, ThinPrismFisheye):
        (k1, k2, k3, k4), (p1, p2), (sx, sy) = (prm[n].tolist() for n in ("k", "p", "s"))
        terms = (k1, k2, p1, p2, k3, k4, sx, sy)
        return ColmapCamera(camera_id, "THIN_PRISM_FISHEYE", W, H, (*f, *map(float, terms)))
    if isinstance(camera, FOV):
        return ColmapCamera(camera_id, "FOV", W, H, (*f, float(prm["omega"])))
    if isinstance(camera, EUCM):
        return ColmapCamera(camera_id, "EUCM", W, H, (*f, float(prm["alpha"]), float(prm["beta"])))
    if isinstance(camera, Pinhole):
        return ColmapCamera(camera_id, "PINHOLE", W, H, tuple(f))
    raise ValueError(
        f"camera: COLMAP has no model for {type(camera).__name__}; fit a KannalaBrandt "
        "(egogeom.cameras.fit) first"
    )


def _read_text(path: Path) -> dict[int, ColmapCamera]:
    out: dict[int, ColmapCamera] = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        f = line.split()
        try:
            cam = ColmapCamera(
                int(f[0]), f[1], int(f[2]), int(f[3]), tuple(float(v) for v in f[4:])
            )
        except (IndexError, ValueError) as err:
            raise ValueError(f"{path}:{n}: {err}") from err
        if cam.camera_id in out:
            raise ValueError(f"{path}:{n}: camera {cam.camera_id} appears twice")
        out[cam.camera_id] = cam
    return out


def _read_binary(path: Path) -> dict[int, ColmapCamera]:
    data = path.read_bytes()
    pos = 0

    def take(fmt: str) -> tuple:
        nonlocal pos
        size = struct.calcsize(fmt)
        if pos + size > len(data):
            raise ValueError(f"{path}: truncated at byte {pos} (needs {size} more)")
        vals = struct.unpack_from(fmt, data, pos)
        pos += size
        return vals

    (count,) = take("<Q")
    out: dict[int, ColmapCamera] = {}
    for _ in range(count):
        cid, mid, W, H = take("<iiQQ")
        if mid not in _BY_ID:
            raise ValueError(f"{path}: camera {cid}: unknown COLMAP model id {mid}")
        name = _BY_ID[mid]
        params = take(f"<{COLMAP_MODELS[name][1]}d")
        try:
            out[cid] = ColmapCamera(cid, name, W, H, tuple(params))
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from err
    if pos != len(data):
        raise ValueError(f"{path}: {len(data) - pos} bytes after the last camera")
    return out


def read_colmap_cameras(path: Path | str) -> dict[int, ColmapCamera]:
    """Reads ``cameras.txt`` or ``cameras.bin`` (by suffix: ``.bin`` is binary) by camera id;
    errors name the file (and the line)."""
    path = Path(path)
    try:
        return _read_binary(path) if path.suffix == ".bin" else _read_text(path)
    except OSError as err:
        raise ValueError(f"{path}: cannot read: {err}") from err


def write_colmap_cameras(path: Path | str, cameras: Mapping[int, ColmapCamera]) -> Path:
    """Writes ``cameras.txt`` or ``cameras.bin`` (by suffix) atomically."""
    path = Path(path)
    cams = [cameras[k] for k in sorted(cameras)]
    if path.suffix == ".bin":
        blob = [struct.pack("<Q", len(cams))]
        for c in cams:
            mid = COLMAP_MODELS[c.model][0]
            blob.append(struct.pack("<iiQQ", c.camera_id, mid, c.width, c.height))
            blob.append(struct.pack(f"<{len(c.params)}d", *c.params))
        return atomic_write_bytes(path, b"".join(blob))
    lines = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
        f"# Number of cameras: {len(cams)}",
    ]
    lines += [
        " ".join(
            [str(c.camera_id), c.model, str(c.width), str(c.height)] + [repr(v) for v in c.params]
        )
        for c in cams
    ]
    return atomic_write_text(path, "\n".join(lines) + "\n")
