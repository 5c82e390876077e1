"""A JSONL log of a run: one JSON object per line (losses per logging step, validation metrics
per evaluation), each written with one ``write`` call and flushed, so a killed run leaves only
whole lines (a torn last line is dropped when reading).

Optionally every record is mirrored to TensorBoard (:class:`TensorBoardMirror`): each number of
a record of kind ``k`` becomes the scalar ``k/<field>`` at the record's ``global_step``.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any

from egogeom.atomic import atomic_write_text

__all__ = ["JSONLLogger", "TensorBoardMirror", "read_jsonl", "require_tensorboard"]

#: Record fields that are not scalars of the run (the step is the scalars' x axis).
_NOT_SCALARS = ("kind", "time", "global_step")


def _clean(v: Any) -> Any:
    """JSON-ready values: non-finite floats become ``None``, tensors/arrays become numbers/lists."""
    if hasattr(v, "tolist"):
        v = v.tolist()
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    return str(v)


def read_jsonl(path: Path | str) -> list[dict[str, Any]]:
    """The records of a JSONL log (an incomplete last line is ignored)."""
    path = Path(path)
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break  # a torn tail from a killed writer
    return out


def require_tensorboard() -> None:
    """Raises ``ImportError`` saying how to install TensorBoard when it is missing."""
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError as err:
        raise ImportError(
            "tensorboard: TrainConfig.tensorboard needs the tensorboard package "
            "(pip install 'egogeom[tensorboard]')"
        ) from err


class TensorBoardMirror:
    """Writes the numbers of JSONL records as TensorBoard scalars into ``folder``.

    ``purge_step``: TensorBoard then drops the events of earlier files at steps >= it (a
    resumed run replays those steps). A fresh mirror (``purge_step=None``) removes the event
    files an earlier run left in ``folder``, as a fresh run starts a fresh ``log.jsonl``.
    """

    def __init__(self, folder: Path | str, purge_step: int | None = None) -> None:
        require_tensorboard()
        from torch.utils.tensorboard import SummaryWriter

        self.folder = Path(folder)
        if purge_step is None and self.folder.is_dir():
            for old in self.folder.glob("events.out.tfevents.*"):
                old.unlink()
        self.writer = SummaryWriter(str(self.folder), purge_step=purge_step)

    def write(self, record: dict[str, Any]) -> None:
        """Adds the record's int and float fields (not bools, not its step or time)."""
        step = record.get("global_step")
        if not isinstance(step, int):
            return
        for k, v in record.items():
            if k not in _NOT_SCALARS and isinstance(v, (int, float)) and not isinstance(v, bool):
                self.writer.add_scalar(f"{record['kind']}/{k}", v, step, walltime=record["time"])
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


class JSONLLogger:
    """Appends records to ``path`` (rank 0 only: pass ``enabled=False`` elsewhere).

    Every record gets ``time`` (Unix seconds) and ``kind`` (``"train"``, ``"eval"``, ...).

    Args:
        tensorboard: also mirror every record into this folder (:class:`TensorBoardMirror`),
            opened at the first record, or by :meth:`truncate_after` with the replayed steps
            purged.
    """

    def __init__(
        self, path: Path | str, enabled: bool = True, tensorboard: Path | str | None = None
    ) -> None:
        self.path = Path(path)
        self.enabled = enabled
        self.tensorboard = Path(tensorboard) if tensorboard is not None else None
        self._mirror: TensorBoardMirror | None = None
        self._mirror_opened = False  # once: a closed mirror is not reopened (nor its files reset)
        if enabled:
            self.path.parent.mkdir(parents=True, exist_ok=True)

    def _open_mirror(self, purge_step: int | None) -> None:
        if self.enabled and self.tensorboard is not None and not self._mirror_opened:
            self._mirror = TensorBoardMirror(self.tensorboard, purge_step)
            self._mirror_opened = True

    def log(self, kind: str, **record: Any) -> None:
        if not self.enabled:
            return
        rec = {"kind": kind, "time": time.time(), **_clean(record)}
        line = json.dumps(rec, allow_nan=False)
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())
        self._open_mirror(None)
        if self._mirror is not None:
            self._mirror.write(rec)

    def truncate_after(self, global_step: int) -> None:
        """Drops records of steps after ``global_step`` (a resumed run replays them), atomically;
        the TensorBoard mirror purges them too."""
        if not self.enabled:
            return
        self._open_mirror(global_step + 1)
        if not self.path.is_file():
            return
        keep = [r for r in read_jsonl(self.path) if int(r.get("global_step", 0)) <= global_step]
        atomic_write_text(self.path, "".join(json.dumps(r) + "\n" for r in keep))

    def close(self) -> None:
        """Closes the TensorBoard mirror (the JSONL file is closed after every record)."""
        if self._mirror is not None:
            self._mirror.close()
            self._mirror = None
