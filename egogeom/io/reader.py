"""Reading the FRAME layout's per-action arrays and JPEG frames, with bounded caches.

:class:`FrameReader` keeps the small per-action arrays in a bounded LRU cache so that a window of
frames never opens an npz file again. ``poses/<cam>.npz`` and ``on_device_poses/<cam>.npz`` hold
``T_world_cam`` (camera -> world): ``joints3D_cc = inv(T_world_cam) @ joints_3D``.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egogeom.io import layout
from egogeom.io.files import (
    DatasetError,
    Decoder,
    decode_jpeg,
    load_npz,
    read_n_frames,
    rigid_from_npz,
)
from egogeom.io.meta import SequenceMeta, list_actions, list_sequences, read_sequence_meta
from egogeom.io.validate import action_problems

__all__ = ["ActionArrays", "FrameReader", "read_action", "shared_action"]


# ---------------------------------------------------------------------------------- actions
@dataclass(frozen=True)
class ActionArrays:
    """The arrays of one action exactly as stored (poses as (N, 4, 4) ``T_world_cam``)."""

    sequence: str
    action: str
    n_frames: int
    joints_3d: np.ndarray  # (N, J, 3) world
    joints_2d: dict[str, np.ndarray]  # view -> (N, J, 2) pixels
    joints_cam: dict[str, np.ndarray]  # view -> (N, J, 3) camera frame
    masks: dict[str, np.ndarray]  # view -> (N, J)
    poses: dict[str, np.ndarray]  # cam -> (N, 4, 4) ground truth T_world_cam
    on_device_poses: dict[str, np.ndarray]  # cam -> (N, 4, 4) VR tracking T_world_cam


def _check_shape(path: Path, name: str, arr: np.ndarray, want: tuple[int, ...]) -> None:
    if arr.shape != want:
        raise DatasetError(
            path, f"{name}: expected shape {want} (n_frames.txt, joints_3D), got {arr.shape}"
        )


def _read_poses(
    folder: Path, cams: Iterable[str], n: int, on_device: bool, optional: Iterable[str] = ()
) -> dict[str, np.ndarray]:
    out = {}
    opt = set(optional)
    for cam in cams:
        path = (
            layout.on_device_pose_path(folder, cam) if on_device else layout.pose_path(folder, cam)
        )
        if cam in opt and not path.is_file():
            continue
        out[cam] = rigid_from_npz(load_npz(path, ("rotations", "translations")), path, n)
    return out


def read_action(
    root: Path | str,
    sequence: str,
    action: str,
    views: Sequence[str] = layout.VIEWS,
    *,
    strict: bool = True,
) -> ActionArrays:
    """Loads every array of an action once, checking shapes against ``n_frames.txt``.

    ``poses/egocam_middle.npz`` is optional (the reader derives the GT middle frame from the left
    camera and the rig when it is missing); the on-device middle pose is required.

    Args:
        strict: also refuse values a model must never see (:func:`egogeom.io.validate.
            action_problems`: complex or non-finite arrays, masks other than 0/1, non-rigid
            poses), naming the first file; ``False`` returns the arrays as stored (what
            ``egogeom check`` does, to list every problem).

    Raises:
        DatasetError: a missing or malformed file, or (``strict``) a bad value.
    """
    folder = layout.action_dir(root, sequence, action)
    if not folder.is_dir():
        raise DatasetError(folder, "missing action folder")
    n = read_n_frames(folder)
    views = [layout.view_name(v) for v in views]
    jpath = layout.joints_3d_path(folder)
    j3d = load_npz(jpath, ("translations",))["translations"]
    if j3d.ndim != 3 or j3d.shape[0] != n or j3d.shape[2] != 3:
        raise DatasetError(
            jpath, f"translations: expected shape ({n}, J, 3) (n_frames.txt = {n}), got {j3d.shape}"
        )
    J = j3d.shape[1]
    j2d, jcc, masks = {}, {}, {}
    for v in views:
        path = layout.joints_view_path(folder, v)
        data = load_npz(path, ("joints2D", "joints3D_cc", "masks"))
        _check_shape(path, "joints2D", data["joints2D"], (n, J, 2))
        _check_shape(path, "joints3D_cc", data["joints3D_cc"], (n, J, 3))
        _check_shape(path, "masks", data["masks"], (n, J))
        j2d[v], jcc[v], masks[v] = data["joints2D"], data["joints3D_cc"], data["masks"]
    cams = [*views, layout.MIDDLE]
    poses = _read_poses(folder, cams, n, on_device=False, optional=(layout.MIDDLE,))
    tracked = _read_poses(folder, cams, n, on_device=True)
    arrays = ActionArrays(sequence, action, n, j3d, j2d, jcc, masks, poses, tracked)
    if strict:
        problems = action_problems(arrays, folder)
        if problems:
            path, msg = problems[0]
            more = len(problems) - 1
            note = f" (and {more} more problem(s); `egogeom check` lists them)" if more else ""
            raise DatasetError(path, msg + note)
    return arrays


# ------------------------------------------------------------------- shared action arrays
#: Bytes of action arrays :func:`shared_action` keeps per process (least recently used go
#: first; a DataLoader worker is a process and keeps its own).
SHARED_BYTES = 256 * 2**20
# key -> (stamp, arrays, their bytes)
_shared: OrderedDict[
    tuple[str, tuple[str, ...], bool], tuple[tuple[Any, ...], ActionArrays, int]
] = OrderedDict()
_shared_bytes = [0]


def _arrays(arrays: ActionArrays) -> list[np.ndarray]:
    out = []
    for value in vars(arrays).values():
        for arr in value.values() if isinstance(value, dict) else [value]:
            if isinstance(arr, np.ndarray):
                out.append(arr)
    return out


def _stamp(folder: Path, views: Sequence[str]) -> tuple[Any, ...]:
    """(path, mtime_ns, size) of every file :func:`read_action` reads (absent: None)."""
    cams = [*views, layout.MIDDLE]
    paths = [layout.n_frames_path(folder), layout.joints_3d_path(folder)]
    paths += [layout.joints_view_path(folder, v) for v in views]
    paths += [layout.pose_path(folder, c) for c in cams]
    paths += [layout.on_device_pose_path(folder, c) for c in cams]
    out: list[tuple[Any, ...]] = []
    for path in paths:
        try:
            st = path.stat()
            out.append((path.name, st.st_mtime_ns, st.st_size))
        except FileNotFoundError:
            out.append((path.name, None))
    return tuple(out)


def shared_action(
    root: Path | str,
    sequence: str,
    action: str,
    views: Sequence[str] = layout.VIEWS,
    *,
    strict: bool = True,
) -> ActionArrays:
    """:func:`read_action` through a per-process cache shared by every reader: runs that train
    one after another in a process (a refiner per seed and frame) decode each action's files
    once. An entry is reused only while its files keep their modification time and size; its
    arrays are read-only (a consumer that wants to change one copies it)."""
    folder = layout.action_dir(root, sequence, action)
    views = tuple(layout.view_name(v) for v in views)
    key = (str(folder.resolve()), views, bool(strict))
    stamp = _stamp(folder, views)
    hit = _shared.get(key)
    if hit is not None and hit[0] == stamp:
        _shared.move_to_end(key)
        return hit[1]
    arrays = read_action(root, sequence, action, views, strict=strict)
    parts = _arrays(arrays)
    for arr in parts:
        arr.setflags(write=False)
    old = _shared.pop(key, None)
    if old is not None:
        _shared_bytes[0] -= old[2]
    size = sum(a.nbytes for a in parts)
    _shared[key] = (stamp, arrays, size)
    _shared_bytes[0] += size
    while _shared_bytes[0] > SHARED_BYTES and len(_shared) > 1:
        _shared_bytes[0] -= _shared.popitem(last=False)[1][2]
    return arrays


# ---------------------------------------------------------------------------------- reader
class FrameReader:
    """A FRAME-layout folder with cached metadata and a bounded LRU cache of action arrays.

    One instance per DataLoader worker (the caches are dropped when pickled, so each worker
    fills its own). ``strict`` (default): refuse what ``egogeom check`` rejects in the values
    (NaN joints or poses, non-rigid rotations, masks other than 0/1, frames of another size than
    their intrinsics), naming the file; ``strict=False`` serves the arrays as stored.
    """

    def __init__(
        self,
        root: Path | str,
        views: Sequence[str] = layout.VIEWS,
        image_size: tuple[int, int] | None = None,
        cache_size: int = 32,
        image_cache_mb: float = 0.0,
        *,
        strict: bool = True,
    ) -> None:
        self.root = Path(root)
        self.strict = bool(strict)
        if not self.root.is_dir():
            raise DatasetError(self.root, "dataset root is not a folder")
        if cache_size < 1:
            raise ValueError(f"cache_size: expected >= 1, got {cache_size}")
        self.views = tuple(layout.view_name(v) for v in views)
        self.image_size = image_size
        self.cache_size = cache_size
        self._meta: dict[str, SequenceMeta] = {}
        self._actions: OrderedDict[tuple[str, str], ActionArrays] = OrderedDict()
        # decoded frames, LRU within a byte budget: overlapping windows decode each JPEG once
        self.image_cache_bytes = int(max(0.0, image_cache_mb) * 2**20)
        self._images: OrderedDict[tuple[str, str, str, int], np.ndarray] = OrderedDict()
        self._image_bytes = 0

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_meta"], state["_actions"] = {}, OrderedDict()
        state["_images"], state["_image_bytes"] = OrderedDict(), 0
        return state

    def sequences(self) -> list[str]:
        return list_sequences(self.root)

    def actions(self, sequence: str) -> list[str]:
        return list_actions(self.root, sequence)

    def n_frames(self, sequence: str, action: str) -> int:
        return read_n_frames(layout.action_dir(self.root, sequence, action))

    def meta(self, sequence: str) -> SequenceMeta:
        if sequence not in self._meta:
            self._meta[sequence] = read_sequence_meta(
                self.root, sequence, self.views, self.image_size, strict=self.strict
            )
        return self._meta[sequence]

    def action(self, sequence: str, action: str) -> ActionArrays:
        key = (sequence, action)
        hit = self._actions.get(key)
        if hit is not None:
            self._actions.move_to_end(key)
            return hit
        arrays = shared_action(self.root, sequence, action, self.views, strict=self.strict)
        self._actions[key] = arrays
        while len(self._actions) > self.cache_size:
            self._actions.popitem(last=False)
        return arrays

    def frame_path(self, sequence: str, action: str, view: str, frame: int) -> Path:
        return layout.frame_path(layout.action_dir(self.root, sequence, action), view, frame)

    def _image(
        self, sequence: str, action: str, view: str, frame: int, decoder: Decoder
    ) -> np.ndarray:
        key = (sequence, action, view, frame)
        hit = self._images.get(key)
        if hit is not None:
            self._images.move_to_end(key)
            return hit
        path = self.frame_path(sequence, action, view, frame)
        img = decode_jpeg(path, decoder)
        intr = self.meta(sequence).intrinsics[view]
        if img.shape[:2] != (intr.height, intr.width):
            raise DatasetError(
                path,
                f"frame is {img.shape[1]}x{img.shape[0]} but the intrinsics "
                f"({layout.intrinsics_path(self.root, sequence, view).name}) are for "
                f"{intr.width}x{intr.height}",
            )
        if img.nbytes <= self.image_cache_bytes:
            img.setflags(write=False)  # shared by later windows
            self._images[key] = img
            self._image_bytes += img.nbytes
            while self._image_bytes > self.image_cache_bytes:
                _, old = self._images.popitem(last=False)
                self._image_bytes -= old.nbytes
        return img

    def images(
        self,
        sequence: str,
        action: str,
        frames: Sequence[int] | np.ndarray,
        decoder: Decoder = "auto",
    ) -> np.ndarray:
        """``(T, V, H, W, 3)`` uint8 frames of the reader's views (through the image cache)."""
        out = [
            [self._image(sequence, action, v, int(f), decoder) for v in self.views] for f in frames
        ]
        try:
            return np.stack([np.stack(row) for row in out])
        except ValueError as err:
            raise DatasetError(
                layout.video_dir(layout.action_dir(self.root, sequence, action), self.views[0]),
                f"frames differ in size ({err})",
            ) from err
