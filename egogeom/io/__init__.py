"""Dataset I/O: the reader interface, the FRAME layout (files, metadata, reader, atomic writer,
checker), an in-memory reader and the windowed Dataset that reads through any reader.

See ``docs/data.md`` for the layout and the conventions (``poses/<cam>.npz`` holds
``T_world_cam``; intrinsics K in pixels or FRAME's normalized form).
"""

from egogeom.io import layout
from egogeom.io.check import CheckReport, Problem, check_dataset
from egogeom.io.dataset import (
    FrameDataset,
    collate,
    folds_by_actor,
    num_windows,
    split_by_action,
    split_by_actor,
)
from egogeom.io.files import DatasetError
from egogeom.io.interface import DatasetReader
from egogeom.io.memory import MemoryReader
from egogeom.io.meta import (
    Intrinsics,
    SequenceMeta,
    actor_of,
    list_actions,
    list_sequences,
    read_sequence_meta,
    resolve_joints,
    stored_views,
)
from egogeom.io.mirror import mirror_item, mirror_pose
from egogeom.io.reader import ActionArrays, FrameReader, read_action
from egogeom.io.writer import ActionWriter, write_action, write_frames, write_sequence_meta

__all__ = [
    "layout",
    "ActionArrays",
    "ActionWriter",
    "CheckReport",
    "DatasetError",
    "DatasetReader",
    "FrameDataset",
    "FrameReader",
    "Intrinsics",
    "MemoryReader",
    "Problem",
    "SequenceMeta",
    "actor_of",
    "check_dataset",
    "collate",
    "folds_by_actor",
    "list_actions",
    "list_sequences",
    "mirror_item",
    "mirror_pose",
    "num_windows",
    "read_action",
    "read_sequence_meta",
    "resolve_joints",
    "split_by_action",
    "split_by_actor",
    "stored_views",
    "write_action",
    "write_frames",
    "write_sequence_meta",
]
