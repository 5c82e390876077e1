"""A dataset held in memory, served through the reader interface (:class:`DatasetReader`).

For data that already sits in arrays (a converted recording, a simulation, a test fixture): the
same windows, cameras and batches as from the FRAME layout on disk, without writing files.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from egogeom.io import layout
from egogeom.io.files import DatasetError, Decoder
from egogeom.io.interface import DatasetReader
from egogeom.io.meta import SequenceMeta
from egogeom.io.reader import ActionArrays

__all__ = ["MemoryReader"]


def _check_action(key: tuple[str, str], a: ActionArrays, views: Sequence[str], where: Path) -> None:
    n = a.n_frames
    if a.joints_3d.ndim != 3 or a.joints_3d.shape[0] != n or a.joints_3d.shape[2] != 3:
        raise DatasetError(
            where, f"{key}: joints_3d: expected ({n}, J, 3), got {a.joints_3d.shape}"
        )
    J = a.joints_3d.shape[1]
    for v in views:
        for name, arrays, want in (
            ("joints_2d", a.joints_2d, (n, J, 2)),
            ("joints_cam", a.joints_cam, (n, J, 3)),
            ("masks", a.masks, (n, J)),
        ):
            if v not in arrays:
                raise DatasetError(where, f"{key}: {name} has no view {v!r}")
            if arrays[v].shape != want:
                raise DatasetError(
                    where, f"{key}: {name}[{v!r}]: expected {want}, got {arrays[v].shape}"
                )
    for name, poses, cams in (
        ("poses", a.poses, list(views)),
        ("on_device_poses", a.on_device_poses, [*views, layout.MIDDLE]),
    ):
        for c in cams:
            if c not in poses or poses[c].shape != (n, 4, 4):
                got = poses[c].shape if c in poses else "nothing"
                raise DatasetError(where, f"{key}: {name}[{c!r}]: expected ({n}, 4, 4), got {got}")


class MemoryReader:
    """Sequences and actions from memory.

    Args:
        metas: sequence -> its :class:`SequenceMeta` (calibration of every served view, rig,
            skeleton).
        actions: ``(sequence, action)`` -> its :class:`ActionArrays` (every served view).
        images: ``(sequence, action)`` -> ``(N, V, H, W, 3)`` uint8 frames in the order of
            ``views`` (optional: a reader without images serves everything else).
        views: the views served (left first).
        root: a name for errors (nothing is read from it).

    Raises:
        DatasetError: an action of an unknown sequence, a missing view, or arrays whose shapes
            disagree with ``n_frames``.
    """

    def __init__(
        self,
        metas: Mapping[str, SequenceMeta],
        actions: Mapping[tuple[str, str], ActionArrays],
        images: Mapping[tuple[str, str], np.ndarray] | None = None,
        views: Sequence[str] = layout.VIEWS,
        root: Path | str = "<memory>",
    ) -> None:
        self.root = Path(root)
        self.views = tuple(layout.view_name(v) for v in views)
        self.cache_size = 1  # everything is in memory already; kept for the interface
        self._metas = dict(metas)
        self._actions = dict(actions)
        self._images = dict(images or {})
        for key, a in self._actions.items():
            if key[0] not in self._metas:
                raise DatasetError(self.root, f"action {key} of a sequence without meta")
            missing = [v for v in self.views if v not in self._metas[key[0]].intrinsics]
            if missing:
                raise DatasetError(self.root, f"sequence {key[0]!r}: no calibration for {missing}")
            _check_action(key, a, self.views, self.root)
        for key, im in self._images.items():
            owner = self._actions.get(key)
            if owner is None:
                raise DatasetError(self.root, f"images of an unknown action {key}")
            want = (owner.n_frames, len(self.views))
            if im.dtype != np.uint8 or im.ndim != 5 or im.shape[:2] != want or im.shape[-1] != 3:
                raise DatasetError(
                    self.root,
                    f"images {key}: expected uint8 ({want[0]}, {want[1]}, H, W, 3), got "
                    f"{im.dtype} {im.shape}",
                )

    @classmethod
    def from_reader(
        cls, reader: DatasetReader, sequences: Sequence[str] | None = None, images: bool = False
    ) -> MemoryReader:
        """Everything ``reader`` serves for ``sequences`` (default: all), loaded into memory."""
        seqs = reader.sequences() if sequences is None else list(sequences)
        metas = {s: reader.meta(s) for s in seqs}
        acts = {(s, a): reader.action(s, a) for s in seqs for a in reader.actions(s)}
        frames = (
            {k: reader.images(k[0], k[1], np.arange(v.n_frames)) for k, v in acts.items()}
            if images
            else None
        )
        return cls(metas, acts, frames, reader.views, reader.root)

    def _action(self, sequence: str, action: str) -> ActionArrays:
        hit = self._actions.get((sequence, action))
        if hit is None:
            raise DatasetError(self.root, f"no action {action!r} in sequence {sequence!r}")
        return hit

    def sequences(self) -> list[str]:
        return sorted(self._metas)

    def actions(self, sequence: str) -> list[str]:
        if sequence not in self._metas:
            raise DatasetError(self.root, f"unknown sequence {sequence!r}")
        return sorted(a for s, a in self._actions if s == sequence)

    def n_frames(self, sequence: str, action: str) -> int:
        return self._action(sequence, action).n_frames

    def meta(self, sequence: str) -> SequenceMeta:
        if sequence not in self._metas:
            raise DatasetError(self.root, f"unknown sequence {sequence!r}")
        return self._metas[sequence]

    def action(self, sequence: str, action: str) -> ActionArrays:
        return self._action(sequence, action)

    def images(
        self,
        sequence: str,
        action: str,
        frames: Sequence[int] | np.ndarray,
        decoder: Decoder = "auto",
    ) -> np.ndarray:
        """``(T, V, H, W, 3)`` uint8 (``decoder`` is ignored: nothing is decoded)."""
        n = self._action(sequence, action).n_frames
        stack = self._images.get((sequence, action))
        if stack is None:
            raise DatasetError(self.root, f"no images for {(sequence, action)}")
        idx = np.asarray(frames, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise DatasetError(self.root, f"{(sequence, action)}: frames outside 0..{n - 1}")
        return stack[idx]
