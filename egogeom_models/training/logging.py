"""A JSONL log of a run: one JSON object per line (losses per logging step, validation metrics
per evaluation), each written with one ``write`` call and flushed, so a killed run leaves only
whole lines (a torn last line is dropped when reading)."""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any

from egogeom.atomic import atomic_write_text

__all__ = ["JSONLLogger", "read_jsonl"]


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


class JSONLLogger:
    """Appends records to ``path`` (rank 0 only: pass ``enabled=False`` elsewhere).

    Every record gets ``time`` (Unix seconds) and ``kind`` (``"train"``, ``"eval"``, ...).
    """

    def __init__(self, path: Path | str, enabled: bool = True) -> None:
        self.path = Path(path)
        self.enabled = enabled
        if enabled:
            self.path.parent.mkdir(parents=True, exist_ok=True)

    def log(self, kind: str, **record: Any) -> None:
        if not self.enabled:
            return
        line = json.dumps({"kind": kind, "time": time.time(), **_clean(record)}, allow_nan=False)
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())

    def truncate_after(self, global_step: int) -> None:
        """Drops records of steps after ``global_step`` (a resumed run replays them), atomically."""
        if not self.enabled or not self.path.is_file():
            return
        keep = [r for r in read_jsonl(self.path) if int(r.get("global_step", 0)) <= global_step]
        atomic_write_text(self.path, "".join(json.dumps(r) + "\n" for r in keep))
