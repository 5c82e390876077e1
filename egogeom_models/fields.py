"""Config fields whose addition changes no recorded config: :func:`added` and
:func:`stable_asdict` (the dicts behind ``config.json``, checkpoints, resume identities and cache
hashes)."""

from __future__ import annotations

import dataclasses
from typing import Any

__all__ = ["OMIT_AT_DEFAULT", "added", "stable_asdict"]

#: Field metadata of a setting added after runs were recorded (see :func:`added`).
OMIT_AT_DEFAULT = "omit_at_default"


def added(default: Any) -> Any:
    """A dataclass field for a setting added to a config after runs, caches and hashes of it
    exist: :func:`stable_asdict` leaves it out while it holds ``default``, so every config
    written before it was added keeps its dict, its hash and its resume identity.

    Example:
        >>> @dataclasses.dataclass
        ... class C:
        ...     a: int = 1
        ...     b: str = added("old")
        >>> stable_asdict(C()), stable_asdict(C(b="new"))
        ({'a': 1}, {'a': 1, 'b': 'new'})
    """
    return dataclasses.field(default=default, metadata={OMIT_AT_DEFAULT: True})


def stable_asdict(obj: Any) -> Any:
    """``dataclasses.asdict`` without the :func:`added` fields that hold their default
    (recursively; lists, tuples and dicts are walked)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if f.metadata.get(OMIT_AT_DEFAULT) and v == f.default:
                continue
            out[f.name] = stable_asdict(v)
        return out
    if isinstance(obj, (list, tuple)):
        return type(obj)(stable_asdict(v) for v in obj)
    if isinstance(obj, dict):
        return {k: stable_asdict(v) for k, v in obj.items()}
    return obj
