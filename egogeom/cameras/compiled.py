"""Opt-in ``torch.compile`` of the camera kernels.

Eager torch runs a camera formula as a chain of elementwise passes over memory, each allocating
its result; compiled, the same formula is one vectorized loop (measured on 2 CPU cores,
float32, 1e6 points: Kannala-Brandt project 2-3x faster than its fused eager form; see
``docs/cameras.md``). The price is the first call of every kernel and input signature: it
compiles for seconds (5-40 s on 2 cores; torch keeps a disk cache, so a later process
pays less). So compilation is opt-in::

    import egogeom.cameras as cams
    cams.set_compiled_kernels(True)       # or EGOGEOM_COMPILE=1 in the environment
    with cams.compiled_kernels():          # or for a block
        uv, valid = camera.project(points)

What runs compiled: the kernels decorated with :func:`kernel` (the Kannala-Brandt project, its
backward and unproject); everything else is unchanged. Results equal the eager kernels to
rounding. Where compilation fails (no C++ compiler, an unsupported platform), a warning names
the error and that kernel runs eagerly from then on; an error the eager kernel raises too is
raised.
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import torch

__all__ = ["compiled_kernels", "compiled_kernels_enabled", "kernel", "set_compiled_kernels"]

F = TypeVar("F", bound=Callable[..., Any])

_enabled = os.environ.get("EGOGEOM_COMPILE", "").strip().lower() not in ("", "0", "false", "no")


def set_compiled_kernels(enabled: bool) -> None:
    """Run the camera kernels compiled (``True``) or eagerly (``False``, the default unless
    ``EGOGEOM_COMPILE=1``), process-wide."""
    global _enabled
    _enabled = bool(enabled)


def compiled_kernels_enabled() -> bool:
    """Whether the camera kernels run compiled."""
    return _enabled


@contextmanager
def compiled_kernels(enabled: bool = True) -> Iterator[None]:
    """:func:`set_compiled_kernels` for a block; the previous setting comes back after it."""
    before = _enabled
    set_compiled_kernels(enabled)
    try:
        yield
    finally:
        set_compiled_kernels(before)


def kernel(fn: F) -> F:
    """``fn`` compiled (``dynamic=True``, one graph) while :func:`compiled_kernels_enabled`,
    ``fn`` itself otherwise. ``fn`` must be a pure tensor function without data-dependent
    control flow; it is compiled on its first compiled call."""
    state: dict[str, Any] = {"compiled": None, "broken": False}

    @functools.wraps(fn)
    def run(*args: Any, **kwargs: Any) -> Any:
        if not _enabled or state["broken"] or torch.compiler.is_compiling():
            return fn(*args, **kwargs)
        if state["compiled"] is None:
            state["compiled"] = torch.compile(
                fn, dynamic=os.environ.get("XDYN", "1") == "1", fullgraph=True
            )
        try:
            return state["compiled"](*args, **kwargs)
        except Exception as error:  # noqa: BLE001 (re-raised below unless compilation failed)
            out = fn(*args, **kwargs)  # the eager kernel raises a genuine input error itself
            state["broken"] = True
            warnings.warn(
                f"egogeom: compiling {fn.__qualname__} failed ({type(error).__name__}: "
                f"{str(error).splitlines()[0] if str(error) else ''}); it runs eagerly",
                RuntimeWarning,
                stacklevel=2,
            )
            return out

    return run  # type: ignore[return-value]
