"""The on-disk store of cached first-stage predictions: paths, the two files, the config hash,
freshness.

Layout (the reference one, or the same tree under a separate cache root)::

    <root>/<sequence>/actions/<action>/cache/<name>/predictions.npz   joints_cam (n, V, J, 3)
                                                                       float32, frames (n,) int64
    <root>/<sequence>/actions/<action>/cache/<name>/meta.json          fold, trained_on, hash, ...

Both files are written atomically, ``meta.json`` last: it marks a complete cache. A cache is
fresh for a run when its ``meta.json`` carries the run's :func:`config_hash`. This module reads
and writes files only; :mod:`egogeom_models.caching` produces the predictions and
:class:`~egogeom_models.data.CachedPredictions` serves them.
"""

from __future__ import annotations

import hashlib
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from egogeom.io import DatasetError, list_actions
from egogeom.io.writer import atomic_write_bytes

__all__ = [
    "PREDICTIONS",
    "META",
    "cache_dir",
    "config_hash",
    "write_cache",
    "read_cache",
    "is_fresh",
    "stale_sequences",
]

PREDICTIONS = "predictions.npz"
META = "meta.json"


def cache_dir(root: Path | str, sequence: str, action: str, name: str) -> Path:
    """``<root>/<sequence>/actions/<action>/cache/<name>``."""
    return Path(root) / sequence / "actions" / action / "cache" / name


def config_hash(obj: Any) -> str:
    """16 hex digits of SHA-256 over the canonical JSON of ``obj`` (a config dict)."""
    text = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def write_cache(
    folder: Path | str, joints_cam: np.ndarray, frames: np.ndarray, meta: dict[str, Any]
) -> None:
    """Writes ``predictions.npz`` then ``meta.json`` atomically (meta last: it marks completion).

    Args:
        joints_cam: (n, V_pred, J, 3) predictions in the camera frames (view 0: left), metres.
        frames: (n,) frame indices of the rows.
    """
    joints_cam = np.asarray(joints_cam, dtype=np.float32)
    frames = np.asarray(frames, dtype=np.int64)
    if joints_cam.ndim != 4 or joints_cam.shape[-1] != 3 or joints_cam.shape[0] != frames.shape[0]:
        raise ValueError(
            f"joints_cam: expected (n, V, J, 3) with n = len(frames) = {frames.shape[0]}, "
            f"got {joints_cam.shape}"
        )
    if not np.isfinite(joints_cam).all():
        raise ValueError("joints_cam: predictions contain NaN or inf")
    folder = Path(folder)
    buf = io.BytesIO()
    np.savez(buf, joints_cam=joints_cam, frames=frames)
    atomic_write_bytes(folder / PREDICTIONS, buf.getvalue())
    atomic_write_bytes(folder / META, (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode())


def read_cache(folder: Path | str) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """``(joints_cam (n, V, J, 3) float32, frames (n,) int64, meta)`` of one action's cache."""
    folder = Path(folder)
    try:
        with np.load(folder / PREDICTIONS, allow_pickle=False) as z:
            joints, frames = z["joints_cam"], z["frames"]
        meta = json.loads((folder / META).read_text())
    except (OSError, KeyError, ValueError) as err:
        raise DatasetError(folder, f"unreadable cached predictions: {err}") from err
    return joints, frames, meta


def is_fresh(folder: Path | str, hash_: str) -> bool:
    """Whether ``folder`` holds a complete cache whose ``meta.json`` says ``hash_``."""
    folder = Path(folder)
    try:
        meta = json.loads((folder / META).read_text())
    except (OSError, ValueError):
        return False
    return meta.get("config_hash") == hash_ and (folder / PREDICTIONS).is_file()


def stale_sequences(
    data_root: Path | str,
    cache_root: Path | str | None,
    sequences: Sequence[str],
    name: str,
    hash_: str,
) -> list[str]:
    """The ``sequences`` (of the dataset at ``data_root``) with at least one action whose cache
    ``name`` under ``cache_root`` (``None``: the dataset folder) is missing or not fresh."""
    root = Path(cache_root) if cache_root is not None else Path(data_root)
    return [
        s
        for s in sequences
        if any(not is_fresh(cache_dir(root, s, a, name), hash_) for a in list_actions(data_root, s))
    ]
