"""SceneEgo (and the MPI egocentric datasets that share its files): the pose pickles, the
image synchronisation and the fisheye calibration.

What a SceneEgo test sequence stores (its README and the authors' loaders): ``imgs/img_%06d.jpg``
(1280 x 1024, one head-mounted fisheye), ``syn.json`` (``{"ego": e, "ext": x}``: image
``e + (ext_id - x)`` shows mocap frame ``ext_id``) and a pose pickle (``local_pose_gt.pkl``, the
README calls it ``annotation.pkl``): a list with, per frame, ``None`` or a dict of ``ext_id``,
``ego_pose_gt`` (15 joints in the camera frame, metres), ``ext_pose_gt`` (the same joints in the
mocap frame), ``ego_camera_matrix`` (4 x 4, the camera's pose in the mocap frame) and
``calib_board_pose``. Joints follow :data:`egogeom.skeleton.MO2CAP2_EGOWHOLEBODY`; the camera
frame is this library's (x right, y down, z forward); the calibration is an OCam JSON
(:meth:`egogeom.cameras.OCam.from_json`, ``fisheye.calibration_05_08.json``).

The pickle is read by an unpickler that builds lists, dicts, numbers, strings and numpy arrays
only, and refuses anything else (a pickle can run code): a file that needs more is an error
naming it, never executed. The camera pose is checked against the two joint sets
(``inv(ego_camera_matrix) @ ext_pose_gt`` must equal ``ego_pose_gt``): it is served as
``T_world_cam`` only where it does.

One camera, not a stereo rig: ``egogeom convert --from sceneego`` writes the sequences as
one-view FRAME-layout data (``views=("left",)``, the middle frame M the camera itself).
"""

from __future__ import annotations

import io
import json
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egogeom.io.files import DatasetError, load_json, numeric_field
from egogeom.io.validate import rigid_problems

__all__ = [
    "SceneEgoSequence",
    "safe_load_pickle",
    "find_sequences",
    "read_sequence",
    "write_fixture",
    "POSE_FILES",
]

#: Pose pickle names, in the order they are looked for.
POSE_FILES = ("local_pose_gt.pkl", "annotation.pkl")

# What a pose pickle may reconstruct: numpy arrays (numpy 1 and 2 module paths) and scalars.
_ALLOWED = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("builtins", "list"),
    ("builtins", "dict"),
    ("builtins", "tuple"),
    ("collections", "OrderedDict"),
}


class _ArraysOnly(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(
            f"refused to load {module}.{name} (only arrays and containers)"
        )


def safe_load_pickle(path: Path | str) -> Any:
    """Loads a pickle of containers, numbers, strings and numpy arrays; anything else raises
    :class:`~egogeom.io.DatasetError` naming the file (nothing in it is executed)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "missing file")
    try:
        return _ArraysOnly(io.BytesIO(path.read_bytes())).load()
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as err:
        raise DatasetError(path, f"unreadable pose pickle ({err})") from err


@dataclass(frozen=True)
class SceneEgoSequence:
    """A sequence's annotated frames (``None`` items of the pickle skipped).

    Attributes:
        folder: the sequence folder; ext_ids: ``(N,)`` mocap frame ids; image_ids: ``(N,)`` the
        ``img_%06d.jpg`` numbers (``syn.json``); joints_cam: ``(N, 15, 3)`` metres, camera frame;
        joints_world: ``(N, 15, 3)`` mocap frame; T_world_cam: ``(N, 4, 4)`` (checked against the
        joints); pose_error_m: the largest ``|inv(T_world_cam) @ joints_world - joints_cam|``.
    """

    folder: Path
    ext_ids: np.ndarray
    image_ids: np.ndarray
    joints_cam: np.ndarray
    joints_world: np.ndarray
    T_world_cam: np.ndarray
    pose_error_m: float

    def image_path(self, i: int) -> Path:
        return self.folder / "imgs" / f"img_{int(self.image_ids[i]):06d}.jpg"


def _item_array(
    path: Path, k: int, item: dict[str, Any], key: str, shape: tuple[int, ...]
) -> np.ndarray:
    if key not in item:
        raise DatasetError(path, f"item {k}: missing key {key!r}")
    return numeric_field(path, f"item {k}: {key}", item[key], shape)


def read_sequence(folder: Path | str, tolerance_m: float = 1e-3) -> SceneEgoSequence:
    """Reads a sequence folder (pose pickle + ``syn.json``).

    Raises:
        DatasetError: a missing or malformed file or item (named), or a camera pose that does
            not map the mocap-frame joints onto the camera-frame ones within ``tolerance_m``.
    """
    folder = Path(folder)
    path = next((folder / n for n in POSE_FILES if (folder / n).is_file()), folder / POSE_FILES[0])
    data = safe_load_pickle(path)
    if not isinstance(data, list):
        raise DatasetError(path, f"expected a list of per-frame dicts, got {type(data).__name__}")
    syn_path = folder / "syn.json"
    syn = load_json(syn_path)
    if not (isinstance(syn, dict) and all(isinstance(syn.get(k), int) for k in ("ego", "ext"))):
        raise DatasetError(syn_path, "expected {'ego': int, 'ext': int}")
    ext_ids, cam, world, poses = [], [], [], []
    for k, item in enumerate(data):
        if item is None:
            continue
        if not isinstance(item, dict):
            raise DatasetError(
                path, f"item {k}: expected a dict or None, got {type(item).__name__}"
            )
        ext = item.get("ext_id")
        if isinstance(ext, bool) or not isinstance(ext, (int, np.integer)):
            raise DatasetError(path, f"item {k}: ext_id: expected an integer, got {ext!r}")
        ext_ids.append(int(ext))
        cam.append(_item_array(path, k, item, "ego_pose_gt", (15, 3)))
        world.append(_item_array(path, k, item, "ext_pose_gt", (15, 3)))
        T = _item_array(path, k, item, "ego_camera_matrix", (4, 4))
        problems = rigid_problems("ego_camera_matrix", T)
        if problems:
            raise DatasetError(path, f"item {k}: {problems[0]}")
        poses.append(T)
    if not ext_ids:
        raise DatasetError(path, "no annotated frame (every item is None)")
    T_world_cam = np.stack(poses)
    joints_cam, joints_world = np.stack(cam), np.stack(world)
    R, t = T_world_cam[:, None, :3, :3], T_world_cam[:, None, :3, 3]
    local = np.einsum("nkji,nkj->nki", R, joints_world - t)
    err = float(np.abs(local - joints_cam).max())
    if err > tolerance_m:
        raise DatasetError(
            path,
            f"inv(ego_camera_matrix) @ ext_pose_gt differs from ego_pose_gt by up to {err:.3g} m "
            f"(tolerance {tolerance_m:g}): ego_camera_matrix is not the camera's pose",
        )
    ext = np.asarray(ext_ids, dtype=np.int64)
    return SceneEgoSequence(
        folder=folder,
        ext_ids=ext,
        image_ids=ext - syn["ext"] + syn["ego"],
        joints_cam=joints_cam,
        joints_world=joints_world,
        T_world_cam=T_world_cam,
        pose_error_m=err,
    )


def find_sequences(root: Path | str) -> list[Path]:
    """Sequence folders under ``root`` (holding a pose pickle and ``syn.json``), sorted; ``root``
    itself when it is one."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(root, "not a folder")
    found = [
        p.parent for n in POSE_FILES for p in root.rglob(n) if (p.parent / "syn.json").is_file()
    ]
    return sorted(set(found))


# A standing body in Mo2Cap2/EgoWholeBody order, metres, y up, facing +z (its right side at -x).
_STANDING = np.array(
    [
        [0.0, 1.50, 0.0],  # neck
        [-0.18, 1.45, 0.0], [-0.22, 1.18, 0.05], [-0.20, 0.95, 0.15],  # right arm
        [0.18, 1.45, 0.0], [0.22, 1.18, 0.05], [0.20, 0.95, 0.15],  # left arm
        [-0.10, 0.95, 0.0], [-0.11, 0.52, 0.05], [-0.12, 0.08, 0.0], [-0.12, 0.03, 0.14],  # r. leg
        [0.10, 0.95, 0.0], [0.11, 0.52, 0.05], [0.12, 0.08, 0.0], [0.12, 0.03, 0.14],  # l. leg
    ]
)  # fmt: skip

#: World rotations of the fixture: its mocap frame with ``up`` along +y or +z.
_FIXTURE_WORLD = {"y": np.eye(3), "z": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])}


def write_fixture(
    folder: Path | str,
    n_frames: int = 4,
    seed: int = 0,
    *,
    size: tuple[int, int] = (80, 64),
    up: str = "y",
    images: bool = True,
) -> Path:
    """A small sequence folder in SceneEgo's layout (for tests and examples). Returns the folder.

    A standing body walking in a mocap frame whose up axis is ``up`` (``"y"`` or ``"z"``), the
    floor 0.25 m below the origin, seen by a head-mounted camera at the neck looking forward and
    down: the pose pickle (per-frame dicts, the first item None as in the released files),
    ``syn.json`` and, with ``images``, noise frames ``imgs/img_%06d.jpg`` of ``size`` (w, h) and
    the calibration ``fisheye.calibration.json`` in the folder (SceneEgo's lens scaled to
    ``size``).
    """
    from egogeom.io.files import pil_or_error

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    C = _FIXTURE_WORLD[up]  # our y-up coordinates -> the fixture's mocap frame
    heading = rng.uniform(-np.pi, np.pi)
    start = np.r_[rng.uniform(-2, 2), -0.25, rng.uniform(-2, 2)]
    pitch = np.radians(55.0)  # the camera looks forward and down
    items: list[dict[str, Any] | None] = [None]
    for i in range(n_frames):
        a = heading + 0.05 * i
        Ry = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
        origin = start + Ry @ np.r_[0.0, 0.0, 0.04 * i]
        body = (_STANDING + rng.normal(0.0, 0.01, _STANDING.shape)) @ Ry.T + origin
        # camera axes in body coordinates (columns): x the body's right, z forward and down
        cp, sp = np.cos(pitch), np.sin(pitch)
        R_cam = Ry @ np.array([[-1.0, 0.0, 0.0], [0.0, -cp, -sp], [0.0, -sp, cp]])
        T = np.eye(4)
        T[:3, :3] = C @ R_cam
        T[:3, 3] = C @ (origin + Ry @ np.r_[0.0, 1.62, 0.1])
        world = body @ C.T
        local = (world - T[:3, 3]) @ T[:3, :3]
        items.append(
            {
                "ext_id": 1000 + i,
                "calib_board_pose": np.eye(4),
                "ego_pose_gt": local,
                "ext_pose_gt": world,
                "image_name": f"img_{400 + i:06d}.jpg",
                "ego_camera_matrix": T,
            }
        )
    (folder / POSE_FILES[0]).write_bytes(pickle.dumps(items))
    (folder / "syn.json").write_text('{"ego": 400, "ext": 1000}')
    if images:
        W, H = size
        k = H / 1024.0
        c2w = np.array([-292.41 * k, 0.0, 1.25e-3 / k])  # a 188 deg lens
        rho = np.linspace(0.0, 512.0 * k, 200)
        elevation = np.arctan2(np.polynomial.polynomial.polyval(rho, c2w), rho)
        w2c = np.polynomial.polynomial.polyfit(elevation, rho, 8)  # its inverse, fitted
        calibration = {
            "name": "fixture", "size": [W, H], "imageCircleRadius": 512.0 * k,
            "intrinsic": [[1, 0, 614.932 * k + (W - 1280 * k) / 2, 0], [0, 1, 527.535 * k, 0],
                          [0, 0, 1, 0], [0, 0, 0, 1]],
            "polynomialC2W": c2w.tolist(), "polynomialW2C": w2c.tolist(), "affine": [1, 0, 0],
        }  # fmt: skip
        (folder / "fisheye.calibration.json").write_text(json.dumps(calibration))
        Image = pil_or_error()
        (folder / "imgs").mkdir(exist_ok=True)
        for i in range(n_frames):
            pixels = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            Image.fromarray(pixels).save(folder / "imgs" / f"img_{400 + i:06d}.jpg", quality=90)
    return folder
