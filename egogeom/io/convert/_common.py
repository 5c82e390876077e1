"""What the converters share: names, the joint tree, the rig's middle frame, projections."""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from egogeom.atomic import atomic_write_bytes

T = TypeVar("T")

_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def safe(name: str) -> str:
    return _SAFE.sub("-", name).strip("-.") or "x"


def name_tree(names: Sequence[str], parents: Sequence[int]) -> list[list[str | None]]:
    return [[None if p < 0 else names[p], n] for n, p in zip(names, parents, strict=True)]


def middle(T_left: np.ndarray, T_right: np.ndarray) -> np.ndarray:
    import torch

    from egogeom.frames import middle_frame

    return middle_frame(torch.from_numpy(T_left), torch.from_numpy(T_right)).numpy()


def project(camera: Any, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import torch

    uv, valid = camera.project(torch.from_numpy(points))
    inside = camera.in_image(uv)
    return uv.numpy(), (valid & inside).numpy()


def consecutive_runs(ids: np.ndarray) -> list[slice]:
    """Runs of consecutive ids (an action is a run of consecutive frames)."""
    cut = np.flatnonzero(np.diff(ids) != 1) + 1
    edges = [0, *cut.tolist(), len(ids)]
    return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def progress_over(items: Sequence[T], unit: str, desc: str, enabled: bool) -> Iterable[T]:
    """``items`` behind a progress bar when ``enabled``."""
    if not enabled:
        return items
    from tqdm import tqdm

    return tqdm(items, unit=unit, desc=desc)


def write_record(out: Path, record: dict[str, Any]) -> None:
    """``convert.json`` at the output root (atomic): the source, the mapping, the errors."""
    text = json.dumps(record, indent=2, sort_keys=True) + "\n"
    atomic_write_bytes(out / "convert.json", text.encode())
