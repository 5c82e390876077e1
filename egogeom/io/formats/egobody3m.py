"""EgoBody3M sequences: world joints, headset poses and the cameras' projected joints.

What the dataset stores (its README and sample metadata): per sequence ``<id>/`` a
``frame%04d.json`` per annotated frame and ``frame%04d_cam{0,1,2,3}.jpg`` (the headset's four
tracking cameras). Each JSON holds ``frame_index``, ``annotation_level``,
``joint_positions_world_cm`` (26 x 3), ``world_from_headset_xf_cm`` (4 x 4, the headset's pose:
headset -> world, centimetres, although its README words it the other way round) and
``projected_joint_positions_cam{N}_px`` (26 x 3: ``u``, ``v`` and a depth whose sign says
whether the joint is in front of the camera). The world is right-handed with y up and the floor
at y ~ 0; the headset frame has x to the wearer's left, y up and z forward. No camera
calibration is published, so the images cannot be unprojected and a sequence cannot be written
in the FRAME layout; what the dataset does give (bodies and head poses in metres, 2D joints per
camera) is read here in this library's conventions:

* metres (``/ 100``), joints in :data:`egogeom.skeleton.EGOBODY3M26` order;
* ``T_world_headset`` as stored (translation in metres) and ``T_world_device``, the same pose in
  OpenCV axes (x right, y down, z forward: ``T_world_headset @ diag(-1, -1, 1, 1)``), the device
  frame of the other datasets' rigs.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egogeom.io.files import DatasetError, load_json, numeric_field
from egogeom.io.validate import rigid_problems

__all__ = [
    "N_CAMERAS",
    "N_JOINTS",
    "HEADSET_TO_DEVICE",
    "EgoBody3MSequence",
    "find_sequences",
    "read_sequence",
    "fixture_cameras",
    "write_fixture",
]

N_CAMERAS = 4
N_JOINTS = 26
#: Headset axes (x left, y up, z forward) -> OpenCV device axes (x right, y down, z forward).
HEADSET_TO_DEVICE = np.diag([-1.0, -1.0, 1.0, 1.0])

_FRAME_RE = re.compile(r"^frame(\d+)\.json$")


@dataclass(frozen=True)
class EgoBody3MSequence:
    """One sequence in this library's units (module docstring).

    Attributes:
        folder: the sequence folder; frames: ``(N,)`` the stored frame indices (the images'
            numbers); annotation_level: ``(N,)``; joints_world: ``(N, 26, 3)`` metres;
        T_world_headset, T_world_device: ``(N, 4, 4)``; joints_2d: ``(N, C, 26, 2)`` pixels;
        depth: ``(N, C, 26)`` metres, the joint's z in camera ``c``'s frame (the third value of
        the projections, centimetres in the files: checked against the samples, where it is an
        affine function of the headset-frame joint with a unit-norm axis); in_front: ``depth > 0``.
    """

    folder: Path
    frames: np.ndarray
    annotation_level: np.ndarray
    joints_world: np.ndarray
    T_world_headset: np.ndarray
    T_world_device: np.ndarray
    joints_2d: np.ndarray
    depth: np.ndarray
    in_front: np.ndarray

    def image_path(self, i: int, camera: int) -> Path:
        """The JPEG of row ``i`` seen by ``camera`` (0..3)."""
        return self.folder / f"frame{int(self.frames[i]):04d}_cam{camera}.jpg"


def find_sequences(root: Path | str) -> list[Path]:
    """Sequence folders under ``root`` (folders holding ``frame%04d.json``), sorted; ``root``
    itself when it is one."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(root, "EgoBody3M root is not a folder")
    found = {p.parent for p in root.rglob("frame*.json") if _FRAME_RE.match(p.name)}
    return sorted(found)


def _array(path: Path, data: dict[str, Any], key: str, shape: tuple[int, ...]) -> np.ndarray:
    if key not in data:
        raise DatasetError(path, f"missing key {key!r}")
    return numeric_field(path, key, data[key], shape)


def read_sequence(folder: Path | str) -> EgoBody3MSequence:
    """Reads every ``frame%04d.json`` of a sequence folder (sorted by frame number).

    Raises:
        DatasetError: a missing or malformed file or key (named), or a headset pose that is
            not rigid.
    """
    folder = Path(folder)
    files = sorted(
        (int(m.group(1)), p)
        for p in folder.glob("frame*.json")
        if (m := _FRAME_RE.match(p.name)) is not None
    )
    if not files:
        raise DatasetError(folder, "no frame%04d.json files")
    frames, levels, joints, poses, uvz = [], [], [], [], []
    for number, path in files:
        data = load_json(path)
        if not isinstance(data, dict):
            raise DatasetError(path, "expected a JSON object")
        index = data.get("frame_index", number)
        if isinstance(index, bool) or not isinstance(index, int) or index != number:
            raise DatasetError(
                path, f"frame_index: expected {number} (the file's number), got {index!r}"
            )
        T = _array(path, data, "world_from_headset_xf_cm", (4, 4))
        T[:3, 3] /= 100.0
        problems = rigid_problems("world_from_headset_xf_cm", T)
        if problems or not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
            raise DatasetError(path, problems[0] if problems else "last row is not [0, 0, 0, 1]")
        frames.append(number)
        level = data.get("annotation_level", 0)
        levels.append(int(level) if isinstance(level, (int, float)) else 0)
        joints.append(_array(path, data, "joint_positions_world_cm", (N_JOINTS, 3)) / 100.0)
        poses.append(T)
        uvz.append(
            np.stack(
                [
                    _array(path, data, f"projected_joint_positions_cam{c}_px", (N_JOINTS, 3))
                    for c in range(N_CAMERAS)
                ]
            )
        )
    T_world_headset = np.stack(poses)
    proj = np.stack(uvz)  # (N, C, 26, 3)
    return EgoBody3MSequence(
        folder=folder,
        frames=np.asarray(frames, dtype=np.int64),
        annotation_level=np.asarray(levels, dtype=np.int64),
        joints_world=np.stack(joints),
        T_world_headset=T_world_headset,
        T_world_device=T_world_headset @ HEADSET_TO_DEVICE,
        joints_2d=proj[..., :2],
        depth=proj[..., 2] / 100.0,
        in_front=proj[..., 2] > 0,
    )


#: The fixture's cameras in the device frame (OpenCV axes): optical axis, centre (m). Their
#: directions are those fitted to EgoBody3M's sample sequence: 0 looks left and down, 3 right and
#: down (the two that see the body), 1 and 2 forward and down.
_FIXTURE_CAMERAS = (
    ((-0.88, 0.47, 0.05), (-0.08, 0.01, 0.0)),
    ((-0.01, 0.34, 0.94), (-0.04, -0.02, 0.05)),
    ((0.01, 0.34, 0.94), (0.04, -0.02, 0.05)),
    ((0.88, 0.48, 0.03), (0.08, 0.01, 0.0)),
)


def fixture_cameras(size: tuple[int, int] = (160, 120)) -> tuple[list[Any], np.ndarray]:
    """The fixture's four Fisheye624 cameras (float64, ``size`` (w, h)) and ``T_device_cam``
    ``(4, 4, 4)``: EgoBody3M's sample lens (fitted) scaled to ``size``."""
    import torch

    from egogeom.cameras import Fisheye624

    W, H = size
    k = W / 640.0
    f64 = torch.float64
    cams, poses = [], []
    for c, (axis, centre) in enumerate(_FIXTURE_CAMERAS):
        z = np.asarray(axis) / np.linalg.norm(axis)
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        T = np.eye(4)
        T[:3, :3] = np.stack([x, np.cross(z, x), z], -1)
        T[:3, 3] = centre
        poses.append(T)
        cams.append(
            Fisheye624(
                fx=torch.tensor(241.0 * k + c, dtype=f64),
                fy=torch.tensor(240.4 * k + c, dtype=f64),
                cx=torch.tensor(317.5 * k, dtype=f64),
                cy=torch.tensor(241.5 * k, dtype=f64),
                k=torch.tensor([-0.028, 0.122, -0.120, 0.060, -0.020, 0.003], dtype=f64),
                p=torch.tensor([-0.002, 0.003], dtype=f64),
                s=torch.zeros(4, dtype=f64),
                width=W,
                height=H,
            )
        )
    return cams, np.stack(poses)


def write_fixture(
    folder: Path | str,
    n_frames: int = 3,
    seed: int = 0,
    start: int = 10,
    *,
    size: tuple[int, int] = (160, 120),
    images: bool = False,
) -> Path:
    """A small sequence folder in EgoBody3M's layout (for tests and examples): a person on the
    floor of a y-up world, the headset at the head, 26 joints seen by the four cameras of
    :func:`fixture_cameras` (their projections exact, joints behind a camera with a negative
    depth) and, with ``images``, noise frames ``frame%04d_cam{c}.jpg`` of ``size``. Returns the
    folder."""
    import torch

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    cams, T_device_cam = fixture_cameras(size)
    for i in range(n_frames):
        yaw = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        T = np.eye(4)
        T[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
        T[:3, 3] = [rng.uniform(-200, 200), 150.0 + rng.uniform(-5, 5), rng.uniform(-200, 200)]
        local = np.stack(
            [
                rng.uniform(-50, 50, N_JOINTS),
                rng.uniform(-150, 0, N_JOINTS),
                rng.uniform(-20, 30, N_JOINTS),
            ],
            -1,
        )  # headset axes: x left, y up, z forward (cm)
        world = local @ T[:3, :3].T + T[:3, 3]
        data: dict[str, Any] = {
            "frame_index": start + i,
            "world_from_headset_xf_cm": T.tolist(),
            "annotation_level": 0,
            "joint_positions_world_cm": world.tolist(),
        }
        device = local / 100.0 @ HEADSET_TO_DEVICE[:3, :3]  # (diagonal: its own inverse)
        for cam in range(N_CAMERAS):
            R, t = T_device_cam[cam, :3, :3], T_device_cam[cam, :3, 3]
            pc = (device - t) @ R
            uv, _ = cams[cam].project(torch.from_numpy(pc))
            data[f"projected_joint_positions_cam{cam}_px"] = np.c_[
                uv.numpy(), 100 * pc[:, 2]
            ].tolist()
        (folder / f"frame{start + i:04d}.json").write_text(json.dumps(data))
        if images:
            from egogeom.io.files import pil_or_error

            Image = pil_or_error()
            for cam in range(N_CAMERAS):
                pixels = rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
                Image.fromarray(pixels).save(folder / f"frame{start + i:04d}_cam{cam}.jpg")
    return folder
