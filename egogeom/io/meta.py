"""A FRAME-layout dataset's sequences and their metadata: intrinsics, rig, skeleton, joint sets.

Conventions (checked by ``egogeom check`` on every dataset):

* ``meta/transforms/<view>_to_egocam_middle.npz`` holds ``T_middle_<view>`` (view -> middle).
* intrinsics ``K`` may be stored in pixels or in FRAME's normalized form (first row / W, second
  row / H); a principal point below 2 means normalized. The image size comes from an explicit
  argument, else the JSON keys ``width``/``height``, else the first JPEG's header.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from egogeom.io import layout
from egogeom.io.files import DatasetError, jpeg_size, load_json, load_npz, rigid_from_npz
from egogeom.io.validate import rigid_problems
from egogeom.skeleton import FRAME69, MO2CAP2, JointSet

__all__ = [
    "Intrinsics",
    "SequenceMeta",
    "list_sequences",
    "list_actions",
    "stored_views",
    "actor_of",
    "parse_intrinsics",
    "parse_index_tree",
    "read_sequence_meta",
    "resolve_joints",
]

# A principal point below this (in units of the stored K) means K is in FRAME's normalized form:
# pixel principal points are about W/2 (hundreds), normalized ones about 0.5.
_NORMALIZED_PP_MAX = 2.0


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


def stored_views(root: Path | str, sequence: str) -> tuple[str, ...]:
    """The views whose intrinsics the sequence stores, in layout order: both for a stereo rig,
    ``("egocam_left",)`` for a one-camera recording; both when it stores none (so that a reader
    reports the missing files)."""
    found = tuple(v for v in layout.VIEWS if layout.intrinsics_path(root, sequence, v).is_file())
    return found or layout.VIEWS


def actor_of(sequence: str) -> str:
    """``"actor03_seq2"`` -> ``"actor03"`` (a prefix such as ``test_`` stays part of the id)."""
    m = layout.ACTOR_RE.match(sequence)
    if m is None:
        raise ValueError(f"sequence {sequence!r}: expected a name of the form 'actorNN_seqK'")
    return m.group("actor")


# ---------------------------------------------------------------------------------- metadata
@dataclass(frozen=True)
class Intrinsics:
    """One camera's calibration as stored.

    FRAME's own form: Kannala-Brandt ``K`` in **pixels** and ``d`` = k1..k4 (``model`` None). Any
    other egogeom camera model (OCam, Double Sphere, ...; datasets converted with ``egogeom
    convert``) is stored as its ``CameraModel.to_dict()`` JSON: ``model`` holds that dict and
    ``K``, ``d`` are None.
    """

    K: np.ndarray | None  # (3, 3) float64, pixels
    d: np.ndarray | None  # (4,) float64
    width: int
    height: int
    #: True when the file held FRAME's normalized K (rows divided by W and H).
    normalized_in_file: bool = False
    #: An egogeom camera dict (``CameraModel.to_dict()``) for models other than FRAME's K + d.
    model: dict[str, Any] | None = None

    def camera(self, dtype: Any = None) -> Any:
        """The ``egogeom.cameras`` camera of this calibration (``KannalaBrandt`` for K + d)."""
        import torch

        from egogeom.cameras.base import camera_from_dict
        from egogeom.cameras.kannala_brandt import KannalaBrandt

        dt = dtype or torch.get_default_dtype()
        if self.model is not None:
            return camera_from_dict(self.model).to(dt)
        assert self.K is not None and self.d is not None
        return KannalaBrandt.from_K_d(
            torch.as_tensor(self.K, dtype=dt),
            torch.as_tensor(self.d, dtype=dt),
            self.width,
            self.height,
        )


def _parse_camera_dict(data: dict[str, Any], path: Path) -> Intrinsics:
    """An egogeom camera dict (``{"model": "ocam", ...}``), validated by building the camera."""
    from egogeom.cameras.base import camera_from_dict

    try:
        cam = camera_from_dict(data)
    except (TypeError, ValueError, KeyError) as err:
        raise DatasetError(path, f"camera {data.get('model')!r}: {err}") from err
    if tuple(cam.batch_shape) != ():
        raise DatasetError(path, f"expected one camera, got batch {tuple(cam.batch_shape)}")
    return Intrinsics(K=None, d=None, width=cam.width, height=cam.height, model=dict(data))


def parse_intrinsics(data: Any, path: Path, image_size: tuple[int, int] | None) -> Intrinsics:
    """Validates ``{"K": 3x3, "d": [k1..k4]}`` and converts K to pixels (see module docstring),
    or an egogeom camera dict (``{"model": ..., ...}``, :class:`Intrinsics`)."""
    if isinstance(data, dict) and "model" in data:
        return _parse_camera_dict(data, path)
    if not isinstance(data, dict) or "K" not in data or "d" not in data:
        raise DatasetError(
            path, "expected a JSON object with keys 'K' and 'd' (or an egogeom camera 'model')"
        )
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
    _check_parents(data, joints, path)
    return [list(r) for r in data], names


def _check_parents(rows: list[Any], joints: list[Any], path: Path) -> None:
    """Every parent is null or a joint of the tree (an index or a name), and following parents
    from any joint ends at a root (no cycle)."""
    index = {j: i for i, j in enumerate(joints)}
    parent_of: dict[int, int | None] = {}
    for i, (parent, joint) in enumerate(rows):
        if parent is None:
            parent_of[i] = None
            continue
        if isinstance(parent, bool) or not isinstance(parent, (int, str)):
            raise DatasetError(path, f"row {i}: parent {parent!r} is not null, an index or a name")
        if isinstance(parent, int) and isinstance(joints[0], str):
            ok, row = 0 <= parent < len(rows), parent
        else:
            ok, row = parent in index, index.get(parent, -1)
        if not ok:
            raise DatasetError(path, f"row {i} ({joint!r}): parent {parent!r} is not a joint")
        parent_of[i] = row
    if not any(p is None for p in parent_of.values()):
        raise DatasetError(path, "no root joint (a row with parent null)")
    for start in range(len(rows)):
        seen: set[int] = set()
        node: int | None = start
        while node is not None:
            if node in seen:
                raise DatasetError(
                    path, f"the parents of row {start} ({joints[start]!r}) form a cycle"
                )
            seen.add(node)
            node = parent_of[node]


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
            names = [layout.view_name(v) for v in views]
            sizes = {v: (self.intrinsics[v].width, self.intrinsics[v].height) for v in names}
            if len(set(sizes.values())) > 1:
                listing = " but ".join(
                    f"{layout.intrinsics_path(self.folder.parent, self.name, v).name} is for "
                    f"{w}x{h}"
                    for v, (w, h) in sizes.items()
                )
                raise DatasetError(
                    layout.intrinsics_path(self.folder.parent, self.name, names[0]).parent,
                    f"{listing}: the views' image sizes must agree (`egogeom check` compares "
                    "them with the frames)",
                )
            cams = [self.intrinsics[v].camera(dtype) for v in names]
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
    *,
    strict: bool = True,
) -> SequenceMeta:
    """Reads intrinsics, rig transforms and skeleton of a sequence.

    Args:
        image_size: ``(W, H)`` of the stored images, used only where the intrinsics JSON has no
            size and the sequence has no JPEG to read it from.
        strict: refuse rig transforms that are not finite and rigid, naming the file (``False``:
            as stored, for ``egogeom check`` to report).
    """
    root = Path(root)
    intr: dict[str, Intrinsics] = {}
    rig: dict[str, np.ndarray] = {}
    for v in map(layout.view_name, views):
        path = layout.intrinsics_path(root, sequence, v)
        stored = stored_views(root, sequence)
        if not path.is_file() and v not in stored and len(stored) < len(layout.VIEWS):
            raise DatasetError(
                path,
                f"missing file (the sequence stores the views {list(stored)} only; a one-camera "
                "recording is read with views=('left',))",
            )
        data = load_json(path)
        size = None
        if not (isinstance(data, dict) and "width" in data and "height" in data):
            jpg = _first_jpeg(root, sequence, v)
            size = jpeg_size(jpg) if jpg is not None else image_size
        intr[v] = parse_intrinsics(data, path, size)
        tpath = layout.transform_path(root, sequence, v)
        rig[v] = rigid_from_npz(load_npz(tpath, ("rotations", "translations")), tpath, None)
        if strict:
            problems = rigid_problems("transform", rig[v])
            if problems:
                raise DatasetError(tpath, problems[0])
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
