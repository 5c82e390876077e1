"""What a dataset reader provides: the interface :class:`~egogeom.io.FrameDataset` reads through.

Any dataset whose recordings can be seen as sequences (one rig calibration each) of actions (runs
of frames) plugs into the windowed dataset, and through it into every learner, by implementing
:class:`DatasetReader`: :class:`~egogeom.io.FrameReader` (the FRAME layout on disk) is the first
implementation, :class:`~egogeom.io.MemoryReader` (arrays already in memory) the second. A reader
returns what is *stored*, in the library's conventions (docs/data.md): metres, right-handed
camera frames with +z along the optical axis, poses as ``T_world_cam`` (camera -> world), joints
in the order of the sequence's skeleton; formats with other conventions convert while reading.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from egogeom.io.files import Decoder
from egogeom.io.meta import SequenceMeta
from egogeom.io.reader import ActionArrays

__all__ = ["DatasetReader"]


@runtime_checkable
class DatasetReader(Protocol):
    """Sequences, actions, per-action arrays, rig metadata and frames of one dataset.

    Attributes:
        root: where the data lives (named in errors; caches may be written beside it).
        views: the camera views served (a subset of ``layout.VIEWS``, left first).
        cache_size: how many actions' arrays the reader keeps (the dataset may raise it).
    """

    root: Path
    views: tuple[str, ...]
    cache_size: int

    def sequences(self) -> list[str]:
        """The sequence names, sorted."""
        ...

    def actions(self, sequence: str) -> list[str]:
        """The sequence's action names, sorted."""
        ...

    def n_frames(self, sequence: str, action: str) -> int:
        """Frames of the action (without reading its arrays)."""
        ...

    def meta(self, sequence: str) -> SequenceMeta:
        """Calibration, rig extrinsics and skeleton of the sequence."""
        ...

    def action(self, sequence: str, action: str) -> ActionArrays:
        """Every per-frame array of the action, for the reader's views."""
        ...

    def images(
        self,
        sequence: str,
        action: str,
        frames: Sequence[int] | np.ndarray,
        decoder: Decoder = "auto",
    ) -> np.ndarray:
        """``(T, V, H, W, 3)`` uint8 frames of the reader's views."""
        ...
