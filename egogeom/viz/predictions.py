"""Predictions as the viewer sees them: :class:`PredictionSource`, the predictions ``.npz`` layout,
and the plug-in hook through which other packages (``egogeom_models``) turn a run folder, a
checkpoint or a cache into sources.

A source is one action's per-frame joints in the **world** frame, ``(T, J, 3)`` metres, with NaN
rows where it has no prediction (a temporal model's first frames), and the joint set that names
its joints. The core never imports a learner: a package that reads its own files registers a
loader under the entry-point group :data:`ENTRY_POINT_GROUP` (``egogeom_models`` does so in
``pyproject.toml``); :func:`open_sources` asks the installed loaders in turn.

The ``.npz`` layout (docs/viewer.md)::

    joints_world  (n, J, 3) float   world frame, metres (required)
    frames        (n,)      int     the action's frame of each row (default: 0 .. n-1)
    jointset      ()        str     a predefined egogeom.skeleton set (default: the dataset's own
                                    skeleton, which then needs the same J)
    name          ()        str     label in the viewer (default: the file's stem)
    sequence      ()        str     when present, must be the sequence shown
    action        ()        str     when present, must be the action shown
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from egogeom.io.files import DatasetError, load_npz
from egogeom.skeleton import JointSet, get_joint_set

__all__ = [
    "ENTRY_POINT_GROUP",
    "PredictionSource",
    "SourceLoader",
    "load_npz_source",
    "save_npz_source",
    "open_sources",
]

#: Entry-point group of source loaders: ``loader(path, data_root, sequence, action)`` returns a
#: list of sources, or None when ``path`` is not something it reads.
ENTRY_POINT_GROUP = "egogeom.prediction_sources"

OPTIONAL_KEYS = ("frames", "jointset", "name", "sequence", "action")

SourceLoader = Callable[[Path, Path, str, str], "list[PredictionSource] | None"]


@dataclass(frozen=True)
class PredictionSource:
    """One method's prediction of one action.

    Attributes:
        name: label shown in the viewer.
        joints_world: ``(T, J, 3)`` float64 world positions in metres, T = the action's frames;
            rows of NaN where the source predicts nothing.
        jointset: the joint set of the J joints (a :class:`~egogeom.skeleton.JointSet`, or the
            name of a predefined one).
    """

    name: str
    joints_world: np.ndarray
    jointset: JointSet | str

    def __post_init__(self) -> None:
        j = np.asarray(self.joints_world, dtype=np.float64)
        if j.ndim != 3 or j.shape[-1] != 3:
            raise ValueError(f"{self.name}: joints_world: expected (T, J, 3), got {j.shape}")
        js = get_joint_set(self.jointset)
        if len(js) != j.shape[1]:
            raise ValueError(
                f"{self.name}: jointset {js.name!r} has {len(js)} joints, joints_world "
                f"has J = {j.shape[1]}"
            )
        rows = np.isfinite(j).all(-1)
        if not (rows.all(-1) | ~rows.any(-1)).all():
            raise ValueError(f"{self.name}: joints_world: a frame is partly NaN (all or none)")
        object.__setattr__(self, "joints_world", j)
        object.__setattr__(self, "jointset", js)

    @property
    def joint_set(self) -> JointSet:
        return get_joint_set(self.jointset)

    @property
    def predicted(self) -> np.ndarray:
        """``(T,)`` frames with a prediction."""
        return np.isfinite(self.joints_world).all((-1, -2))


def _text(z: dict[str, np.ndarray], key: str) -> str | None:
    return str(z[key].item()) if key in z else None


def load_npz_source(
    path: Path | str, n_frames: int, skeleton: JointSet, sequence: str, action: str
) -> PredictionSource:
    """Reads a predictions ``.npz`` (module docstring) for an action of ``n_frames`` frames whose
    stored skeleton is ``skeleton``.

    Raises:
        DatasetError: a missing key, a bad shape, frames out of range, or a file made for
            another sequence or action.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as raw:
            optional = [k for k in OPTIONAL_KEYS if k in raw.files]
    except (OSError, ValueError) as err:
        raise DatasetError(path, f"unreadable npz ({type(err).__name__}: {err})") from err
    z = load_npz(path, ["joints_world", *optional])
    joints = np.asarray(z["joints_world"], dtype=np.float64)
    if joints.ndim != 3 or joints.shape[-1] != 3:
        raise DatasetError(path, f"joints_world: expected (n, J, 3), got {joints.shape}")
    frames = np.asarray(z.get("frames", np.arange(len(joints))))
    if frames.shape != (len(joints),) or not np.issubdtype(frames.dtype, np.integer):
        raise DatasetError(path, f"frames: expected ({len(joints)},) integers, got {frames.shape}")
    if len(frames) and (frames.min() < 0 or frames.max() >= n_frames):
        raise DatasetError(path, f"frames: expected 0 <= frame < {n_frames} ({sequence}/{action})")
    for key, want in (("sequence", sequence), ("action", action)):
        got = _text(z, key)
        if got is not None and got != want:
            raise DatasetError(path, f"{key}: the file is for {got!r}, the viewer shows {want!r}")
    name = _text(z, "jointset")
    js = get_joint_set(name) if name is not None else skeleton
    out = np.full((n_frames, joints.shape[1], 3), np.nan)
    out[frames] = joints
    try:
        return PredictionSource(_text(z, "name") or path.stem, out, js)
    except ValueError as err:
        raise DatasetError(path, str(err)) from err


def save_npz_source(
    path: Path | str,
    joints_world: np.ndarray,
    *,
    frames: Sequence[int] | np.ndarray | None = None,
    jointset: str | None = None,
    name: str | None = None,
    sequence: str | None = None,
    action: str | None = None,
) -> Path:
    """Writes the ``.npz`` layout (module docstring) atomically; returns the path."""
    import io

    from egogeom.atomic import atomic_write_bytes

    arrays: dict[str, np.ndarray] = {"joints_world": np.asarray(joints_world, dtype=np.float32)}
    if frames is not None:
        arrays["frames"] = np.asarray(frames, dtype=np.int64)
    for key, value in (
        ("jointset", jointset),
        ("name", name),
        ("sequence", sequence),
        ("action", action),
    ):
        if value is not None:
            arrays[key] = np.array(value)
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    return atomic_write_bytes(path, buf.getvalue())


def _plugin_loaders() -> list[tuple[str, SourceLoader]]:
    return [(ep.name, ep.load()) for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)]


def _read(
    path: Path,
    data_root: Path,
    sequence: str,
    action: str,
    n_frames: int,
    skeleton: JointSet,
    loaders: list[tuple[str, SourceLoader]],
) -> list[PredictionSource]:
    if not path.exists():
        raise FileNotFoundError(f"run: {path} does not exist")
    if path.is_file() and path.suffix == ".npz":
        return [load_npz_source(path, n_frames, skeleton, sequence, action)]
    for _, load in loaders:
        found = load(path, data_root, sequence, action)
        if found is not None:
            return found
    names = ", ".join(n for n, _ in loaders) or "none installed"
    raise ValueError(
        f"run: {path} is not a predictions .npz and no loader reads it (loaders: {names}; "
        "egogeom_models reads run folders, checkpoints and caches)"
    )


def open_sources(
    paths: Sequence[Path | str],
    data_root: Path | str,
    sequence: str,
    action: str,
    n_frames: int,
    skeleton: JointSet,
) -> list[PredictionSource]:
    """Every source behind ``paths``: a predictions ``.npz`` is read here, anything else by the
    first installed loader (:data:`ENTRY_POINT_GROUP`) that recognises it. Names are made
    unique (``name``, ``name_2``, ...).

    Raises:
        FileNotFoundError: a path that does not exist.
        ValueError: a path no loader reads, or a source whose frame count is not ``n_frames``.
    """
    loaders = _plugin_loaders() if any(Path(p).suffix != ".npz" for p in paths) else []
    seen: dict[str, int] = {}
    out: list[PredictionSource] = []
    for p in paths:
        for s in _read(Path(p), Path(data_root), sequence, action, n_frames, skeleton, loaders):
            if s.joints_world.shape[0] != n_frames:
                raise ValueError(
                    f"run: {s.name} has {s.joints_world.shape[0]} frames, "
                    f"{sequence}/{action} has {n_frames}"
                )
            seen[s.name] = seen.get(s.name, 0) + 1
            if seen[s.name] > 1:
                s = PredictionSource(f"{s.name}_{seen[s.name]}", s.joints_world, s.jointset)
            out.append(s)
    return out
