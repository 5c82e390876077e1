"""One writer per folder: an advisory lock that a second job on the same folder fails on at once.

:func:`folder_lock` holds ``fcntl.flock`` on ``<folder>/.egogeom.lock`` (POSIX) for the duration
of a job and writes the holder's PID into it; the file is removed when the job ends. The kernel
drops the lock when the holder exits, however it exits, so a killed job never leaves a stale lock
(only the hidden file, which readers skip and the next job takes over).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["LOCK_NAME", "FolderInUseError", "folder_lock"]

#: The lock file's name inside the locked folder.
LOCK_NAME = ".egogeom.lock"


class FolderInUseError(OSError):
    """Another process holds the folder's lock."""


@contextmanager
def folder_lock(folder: Path | str, job: str = "a job") -> Iterator[Path]:
    """Holds the folder's lock while the block runs; yields the lock file's path.

    Raises:
        FolderInUseError: another process holds it (the message names its PID).
    """
    import fcntl  # POSIX only; imported here so `import egogeom.io` works everywhere

    folder = Path(folder)
    path = folder / LOCK_NAME
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise FolderInUseError(
                f"{folder}: in use by PID {holder} ({job} writing there); wait for it to finish "
                "or give this job another folder"
            ) from None
        # The holder before us unlinks the file when it is done: if we locked a file that is no
        # longer at ``path``, another process may lock the new one, so start over.
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield path
    finally:
        path.unlink(missing_ok=True)  # before unlocking: nobody can lock a file we then remove
        os.close(fd)  # releases the lock
