"""Threads and processes of the generator: torch on one thread while generating (reproducible
float reductions), spawned workers with one BLAS / OpenMP thread each."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator

import torch

__all__ = ["single_thread", "worker_init", "single_threaded_children", "keep_freed_memory"]


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """torch on one thread (reproducible reductions); restores the caller's setting."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def worker_init() -> None:
    torch.set_num_threads(1)
    for k in _THREAD_VARS:
        os.environ.setdefault(k, "1")
    keep_freed_memory()


def keep_freed_memory() -> None:
    """glibc: keep freed large blocks for reuse instead of returning them to the system, so
    that the renderer's per-frame arrays (hundreds of kB each) are not page-faulted in anew on
    every allocation (a large share of the numpy time on a busy machine). No-op elsewhere."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 30)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 1 << 30)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        pass


@contextlib.contextmanager
def single_threaded_children() -> Iterator[None]:
    """Spawned workers start with one BLAS / OpenMP thread (set before numpy loads there)."""
    before = {k: os.environ.get(k) for k in _THREAD_VARS}
    for k in _THREAD_VARS:
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
