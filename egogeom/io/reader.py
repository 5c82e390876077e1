"""Reading the FRAME layout: discovery, per-sequence metadata, per-action arrays, JPEG frames.

Everything a dataset folder contains is data, never code: arrays come from
``np.load(..., allow_pickle=False)``, metadata from ``json``. Every failure names the file
(:class:`DatasetError`). :class:`FrameReader` keeps the small per-action arrays in a bounded
LRU cache so that a window of frames never opens an npz file again.

Conventions (checked by ``egogeom check`` on every dataset):

* ``poses/<cam>.npz`` and ``on_device_poses/<cam>.npz`` hold ``T_world_cam`` (camera -> world):
  ``joints3D_cc = inv(T_world_cam) @ joints_3D``.
* ``meta/transforms/<view>_to_egocam_middle.npz`` holds ``T_middle_<view>`` (view -> middle).
* intrinsics ``K`` may be stored in pixels or in FRAME's normalized form (first row / W, second
  row / H); a principal point below 2 means normalized. The image size comes from an explicit
  argument, else the JSON keys ``width``/``height``, else the first JPEG's header.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections import OrderedDict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from egogeom.io import layout
from egogeom.skeleton import FRAME69, MO2CAP2, JointSet

__all__ = [
    "DatasetError",
    "Intrinsics",
    "SequenceMeta",
    "ActionArrays",
    "FrameReader",
    "list_sequences",
    "list_actions",
    "actor_of",
    "read_n_frames",
    "read_sequence_meta",
    "read_action",
    "load_npz",
    "rigid_from_npz",
    "jpeg_size",
    "decode_jpeg",
    "resolve_joints",
    "pil_or_error",
]

Decoder = Literal["auto", "pil", "torchvision"]

# A principal point below this (in units of the stored K) means K is in FRAME's normalized form:
# pixel principal points are about W/2 (hundreds), normalized ones about 0.5.
_NORMALIZED_PP_MAX = 2.0


class DatasetError(ValueError):
    """A file of a dataset folder is missing, unreadable or inconsistent; ``path`` names it."""

    def __init__(self, path: Path | str, message: str) -> None:
        self.path = Path(path)
        self.detail = message
        super().__init__(f"{self.path}: {message}")


# ---------------------------------------------------------------------------------- primitives
def load_npz(path: Path, keys: Sequence[str]) -> dict[str, np.ndarray]:
    """Loads the arrays ``keys`` of an npz file fully into memory (never unpickles).

    Raises:
        DatasetError: the file is missing, corrupt/truncated, or lacks one of ``keys``.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "missing file")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise DatasetError(
                    path, f"missing key(s) {missing}; the file has {sorted(data.files)}"
                )
            return {k: np.asarray(data[k]) for k in keys}
    except DatasetError:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as err:
        raise DatasetError(
            path, f"corrupt or unreadable npz ({type(err).__name__}: {err})"
        ) from err


def load_json(path: Path) -> Any:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "missing file")
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as err:
        raise DatasetError(path, f"corrupt or unreadable JSON ({err})") from err


def read_n_frames(action_folder: Path) -> int:
    path = layout.n_frames_path(Path(action_folder))
    if not path.is_file():
        raise DatasetError(path, "missing file")
    text = path.read_text(encoding="utf-8", errors="replace").strip()
    try:
        n = int(text)
    except ValueError as err:
        raise DatasetError(path, f"expected one integer, got {text[:40]!r}") from err
    if n < 0:
        raise DatasetError(path, f"expected a non-negative frame count, got {n}")
    return n


def rigid_from_npz(data: Mapping[str, np.ndarray], path: Path, n: int | None) -> np.ndarray:
    """``rotations`` (n,3,3) / (3,3) and ``translations`` (n,3) / (3,) -> (n,4,4) / (4,4).

    Singleton dims (e.g. translations (n,3,1) or (1,3)) are squeezed, as in FRAME's own loader.
    The dtype of the stored rotations is kept (so a write/read round trip is exact).
    """
    R, t = np.asarray(data["rotations"]), np.asarray(data["translations"])
    want_R = (3, 3) if n is None else (n, 3, 3)
    want_t = (3,) if n is None else (n, 3)
    if R.shape != want_R and R.size == math.prod(want_R):
        R = R.reshape(want_R)
    if t.shape != want_t and t.size == math.prod(want_t):
        t = t.reshape(want_t)
    if R.shape != want_R:
        raise DatasetError(path, f"rotations: expected shape {want_R}, got {R.shape}")
    if t.shape != want_t:
        raise DatasetError(path, f"translations: expected shape {want_t}, got {t.shape}")
    if not (np.issubdtype(R.dtype, np.floating) and np.issubdtype(t.dtype, np.floating)):
        raise DatasetError(path, f"expected floating arrays, got {R.dtype} and {t.dtype}")
    dtype = np.result_type(R.dtype, t.dtype)
    T = np.zeros(R.shape[:-2] + (4, 4), dtype=dtype)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1
    return T


def pil_or_error() -> Any:
    """Imports Pillow, or fails naming the extras that install it."""
    try:
        from PIL import Image
    except ImportError as err:  # pragma: no cover - Pillow is in the dev environment
        raise ImportError(
            "reading or writing JPEG frames needs Pillow: "
            'pip install -e ".[synth]" (or ".[models]")'
        ) from err
    return Image


def jpeg_size(path: Path) -> tuple[int, int]:
    """``(width, height)`` from a JPEG header, without decoding the pixels."""
    Image = pil_or_error()
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "missing file")
    try:
        with Image.open(path) as im:
            return int(im.size[0]), int(im.size[1])
    except (OSError, SyntaxError, ValueError) as err:
        raise DatasetError(path, f"not a readable image ({err})") from err


def _torchvision_io() -> Any | None:
    try:
        import torchvision.io as tvio
    except ImportError:
        return None
    return tvio


def decode_jpeg(path: Path, decoder: Decoder = "auto") -> np.ndarray:
    """Decodes one JPEG to ``(H, W, 3)`` uint8 RGB.

    ``decoder="auto"`` and ``"pil"`` use Pillow; ``"torchvision"`` uses
    ``torchvision.io.decode_jpeg`` (deprecated there since 0.29, hence opt-in). The two may
    differ by a grey level.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "missing file")
    if decoder not in ("auto", "pil", "torchvision"):
        raise ValueError(f"decoder: expected 'auto', 'pil' or 'torchvision', got {decoder!r}")
    tvio = _torchvision_io() if decoder == "torchvision" else None
    if decoder == "torchvision" and tvio is None:
        raise ImportError('decoder="torchvision" needs torchvision: pip install -e ".[models]"')
    try:
        if tvio is not None:
            data = tvio.read_file(str(path))
            img = tvio.decode_jpeg(data, mode=tvio.ImageReadMode.RGB)
            return img.permute(1, 2, 0).numpy()
        Image = pil_or_error()
        with Image.open(path) as im:
            return np.array(im if im.mode == "RGB" else im.convert("RGB"))
    except (OSError, RuntimeError, SyntaxError, ValueError) as err:
        raise DatasetError(path, f"corrupt or unreadable JPEG ({err})") from err


# ---------------------------------------------------------------------------------- discovery
def list_sequences(root: Path | str) -> list[str]:
    """Sorted names of the sequence folders (with ``meta/`` or ``actions/``) under ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(root, "dataset root is not a folder")
    return sorted(
        p.name
        for p in root.iterdir()
        if p.is_dir()
        and not layout.is_hidden(p.name)
        and ((p / "meta").is_dir() or (p / "actions").is_dir())
    )


def list_actions(root: Path | str, sequence: str) -> list[str]:
    """Sorted names of the complete action folders of a sequence (writer staging is skipped)."""
    folder = layout.actions_dir(root, sequence)
    if not folder.is_dir():
        raise DatasetError(folder, "missing folder")
    return sorted(p.name for p in folder.iterdir() if p.is_dir() and not layout.is_hidden(p.name))


def actor_of(sequence: str) -> str:
    """``"actor03_seq2"`` -> ``"actor03"`` (a prefix such as ``test_`` stays part of the id)."""
    m = layout.ACTOR_RE.match(sequence)
    if m is None:
        raise ValueError(f"sequence {sequence!r}: expected a name of the form 'actorNN_seqK'")
    return m.group("actor")


# ---------------------------------------------------------------------------------- metadata
@dataclass(frozen=True)
class Intrinsics:
    """One camera's calibration as stored: Kannala-Brandt ``K`` in **pixels** and ``d`` = k1..k4."""

    K: np.ndarray  # (3, 3) float64, pixels
    d: np.ndarray  # (4,) float64
    width: int
    height: int
    #: True when the file held FRAME's normalized K (rows divided by W and H).
    normalized_in_file: bool = False

    def camera(self, dtype: Any = None) -> Any:
        """The ``egogeom.cameras.KannalaBrandt`` camera of this calibration."""
        import torch

        from egogeom.cameras.kannala_brandt import KannalaBrandt

        dt = dtype or torch.get_default_dtype()
        return KannalaBrandt.from_K_d(
            torch.as_tensor(self.K, dtype=dt),
            torch.as_tensor(self.d, dtype=dt),
            self.width,
            self.height,
        )


def parse_intrinsics(data: Any, path: Path, image_size: tuple[int, int] | None) -> Intrinsics:
    """Validates ``{"K": 3x3, "d": [k1..k4]}`` and converts K to pixels (see module docstring)."""
    if not isinstance(data, dict) or "K" not in data or "d" not in data:
        raise DatasetError(path, "expected a JSON object with keys 'K' and 'd'")
    try:
        K = np.asarray(data["K"], dtype=np.float64)
        d = np.asarray(data["d"], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as err:
        raise DatasetError(path, f"K and d must be numbers ({err})") from err
    if K.shape != (3, 3):
        raise DatasetError(path, f"K: expected shape (3, 3), got {K.shape}")
    if d.shape != (4,):
        raise DatasetError(
            path, f"d: expected 4 Kannala-Brandt coefficients k1..k4, got {d.shape[0]}"
        )
    if not (np.isfinite(K).all() and np.isfinite(d).all()):
        raise DatasetError(path, "K or d contains NaN or infinite values")
    if image_size is None:
        if "width" in data and "height" in data:
            image_size = (int(data["width"]), int(data["height"]))
        elif "image_size" in data:
            image_size = (int(data["image_size"][0]), int(data["image_size"][1]))
    if image_size is None:
        raise DatasetError(
            path,
            "image size unknown: no JPEG frames and no 'width'/'height' keys; "
            "pass image_size=(W, H)",
        )
    W, H = int(image_size[0]), int(image_size[1])
    if W <= 0 or H <= 0:
        raise DatasetError(path, f"image size must be positive, got {W}x{H}")
    normalized = max(abs(K[0, 2]), abs(K[1, 2])) < _NORMALIZED_PP_MAX
    if normalized:
        K = np.diag([float(W), float(H), 1.0]) @ K
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise DatasetError(
            path, f"K: focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}"
        )
    return Intrinsics(K=K, d=d, width=W, height=H, normalized_in_file=bool(normalized))


def _skeleton_names(n: int) -> tuple[str, ...] | None:
    """FRAME's 69 joint names (``egogeom.skeleton.FRAME69``) for an index tree of ``n`` joints."""
    return FRAME69.names if n == len(FRAME69) else None


def parse_index_tree(data: Any, path: Path) -> tuple[list[list[Any]], tuple[str, ...] | None]:
    """Validates ``[[parent|null, joint], ...]``; returns the rows and the joint names if known.

    ``joint`` is a name (our writer's default) or an index (as FRAME's loader reads it, with the
    names of ``egogeom.skeleton.FRAME69``); ``parent`` is null, an index or a name.
    """
    if not isinstance(data, list) or not data:
        raise DatasetError(path, "expected a non-empty list of [parent, joint] pairs")
    for i, row in enumerate(data):
        if not isinstance(row, list) or len(row) != 2:
            raise DatasetError(path, f"row {i}: expected [parent|null, joint], got {row!r}")
    joints = [row[1] for row in data]
    if all(isinstance(j, str) for j in joints):
        names: tuple[str, ...] | None = tuple(joints)
        if len(set(joints)) != len(joints):
            raise DatasetError(path, "joint names are not unique")
    elif all(isinstance(j, int) and not isinstance(j, bool) for j in joints):
        if sorted(joints) != list(range(len(joints))):
            raise DatasetError(path, f"joint indices must be 0..{len(joints) - 1}")
        names = _skeleton_names(len(joints))
    else:
        raise DatasetError(path, "joints must be all names or all indices")
    return [list(r) for r in data], names


@dataclass(frozen=True)
class SequenceMeta:
    """What ``<sequence>/meta`` holds, parsed and validated."""

    name: str
    folder: Path  # root/<sequence>
    intrinsics: dict[str, Intrinsics]  # view -> calibration
    T_middle_cam: dict[str, np.ndarray]  # view -> (4, 4) maps view points to the middle frame
    index_tree: list[list[Any]]
    joint_names: tuple[str, ...] | None
    _cameras: dict[Any, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_joints(self) -> int:
        return len(self.index_tree)

    def joint_set(self, joint_names: Sequence[str] | None = None) -> JointSet:
        """The stored skeleton as an ``egogeom.skeleton.JointSet`` (names and parents)."""
        names = joint_names if joint_names is not None else self.joint_names
        return JointSet.from_index_tree(self.index_tree, names, name=self.name)

    def cameras(self, views: Sequence[str] = layout.VIEWS, dtype: Any = None) -> Any:
        """The views' ``KannalaBrandt`` cameras stacked to batch shape ``(V,)`` (cached)."""
        key = (tuple(views), dtype)
        if key not in self._cameras:
            cams = [self.intrinsics[layout.view_name(v)].camera(dtype) for v in views]
            self._cameras[key] = type(cams[0]).stack(cams, 0)
        return self._cameras[key]


def _first_jpeg(root: Path, sequence: str, view: str) -> Path | None:
    folder = layout.actions_dir(root, sequence)
    if not folder.is_dir():
        return None
    for action in sorted(
        p for p in folder.iterdir() if p.is_dir() and not layout.is_hidden(p.name)
    ):
        first = layout.frame_path(action, view, 0)
        if first.is_file():
            return first
    return None


def read_sequence_meta(
    root: Path | str,
    sequence: str,
    views: Sequence[str] = layout.VIEWS,
    image_size: tuple[int, int] | None = None,
) -> SequenceMeta:
    """Reads intrinsics, rig transforms and skeleton of a sequence.

    Args:
        image_size: ``(W, H)`` of the stored images, used only where the intrinsics JSON has no
            size and the sequence has no JPEG to read it from.
    """
    root = Path(root)
    intr: dict[str, Intrinsics] = {}
    rig: dict[str, np.ndarray] = {}
    for v in map(layout.view_name, views):
        path = layout.intrinsics_path(root, sequence, v)
        data = load_json(path)
        size = None
        if not (isinstance(data, dict) and "width" in data and "height" in data):
            jpg = _first_jpeg(root, sequence, v)
            size = jpeg_size(jpg) if jpg is not None else image_size
        intr[v] = parse_intrinsics(data, path, size)
        tpath = layout.transform_path(root, sequence, v)
        rig[v] = rigid_from_npz(load_npz(tpath, ("rotations", "translations")), tpath, None)
    tree_path = layout.index_tree_path(root, sequence)
    tree, names = parse_index_tree(load_json(tree_path), tree_path)
    return SequenceMeta(
        name=sequence,
        folder=layout.sequence_dir(root, sequence),
        intrinsics=intr,
        T_middle_cam=rig,
        index_tree=tree,
        joint_names=names,
    )


def resolve_joints(
    joints: str | Sequence[str] | Sequence[int],
    meta: SequenceMeta,
    joint_names: Sequence[str] | None = None,
) -> np.ndarray:
    """Indices into the stored joint axis for ``joints``.

    Args:
        joints: ``"all"``, ``"mo2cap2"`` (the 15 evaluation joints, selected by name), a list of
            names, or a list of indices.
        joint_names: names of the stored joints, overriding what the index tree provides.
    """
    n = meta.n_joints
    if isinstance(joints, str) and joints == "all":
        return np.arange(n)
    if isinstance(joints, str):
        if joints.lower() != "mo2cap2":
            raise ValueError(f"joints: expected 'all', 'mo2cap2' or a list, got {joints!r}")
        wanted: list[Any] = list(MO2CAP2.names)
    else:
        wanted = list(joints)
    if all(isinstance(j, (int, np.integer)) and not isinstance(j, bool) for j in wanted):
        idx = np.asarray(wanted, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise ValueError(f"joints: indices must lie in [0, {n}), got {wanted}")
        return idx
    names = tuple(joint_names) if joint_names is not None else meta.joint_names
    tree = meta.folder / "meta" / "skeleton" / "index_tree.json"
    if names is None:
        raise DatasetError(
            tree,
            "joints are stored by index and there are not 69 of them (FRAME69), so their names are "
            "unknown; pass joint_names=... or joints as indices",
        )
    if len(names) != n:
        raise ValueError(f"joint_names: expected {n} names, got {len(names)}")
    lookup = {name: i for i, name in enumerate(names)}
    missing = [w for w in wanted if w not in lookup]
    if missing:
        raise DatasetError(tree, f"joints {missing} not in the skeleton ({n} joints)")
    return np.asarray([lookup[w] for w in wanted], dtype=np.int64)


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
    root: Path | str, sequence: str, action: str, views: Sequence[str] = layout.VIEWS
) -> ActionArrays:
    """Loads every array of an action once, checking shapes against ``n_frames.txt``.

    ``poses/egocam_middle.npz`` is optional (the reader derives the GT middle frame from the left
    camera and the rig when it is missing); the on-device middle pose is required.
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
    return ActionArrays(sequence, action, n, j3d, j2d, jcc, masks, poses, tracked)


# ---------------------------------------------------------------------------------- reader
class FrameReader:
    """A FRAME-layout folder with cached metadata and a bounded LRU cache of action arrays.

    One instance per DataLoader worker (the caches are dropped when pickled, so each worker
    fills its own).
    """

    def __init__(
        self,
        root: Path | str,
        views: Sequence[str] = layout.VIEWS,
        image_size: tuple[int, int] | None = None,
        cache_size: int = 32,
        image_cache_mb: float = 0.0,
    ) -> None:
        self.root = Path(root)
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
                self.root, sequence, self.views, self.image_size
            )
        return self._meta[sequence]

    def action(self, sequence: str, action: str) -> ActionArrays:
        key = (sequence, action)
        hit = self._actions.get(key)
        if hit is not None:
            self._actions.move_to_end(key)
            return hit
        arrays = read_action(self.root, sequence, action, self.views)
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
        img = decode_jpeg(self.frame_path(sequence, action, view, frame), decoder)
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
