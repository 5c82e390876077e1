"""Optional dependencies of the ``synth`` extra: imported on first use, failing with an error
that names the extra (importing :mod:`egogeom.synth` itself needs torch and numpy only)."""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["require"]

_MISSING_SYNTH = 'the synthetic data generator needs its extra: pip install -e ".[synth]"'


def require(module: str) -> Any:
    """Imports an optional dependency of the ``synth`` extra or fails naming the extra."""
    try:
        return importlib.import_module(module)
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(f"{module} is missing; {_MISSING_SYNTH}") from err
