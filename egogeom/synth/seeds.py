"""The random streams of a synthetic dataset: every one a ``numpy.random.SeedSequence`` of
``(seed, stream, actor, session, action, ...)``, so that nothing depends on the global RNGs, the
worker that renders an action, or the order of the work."""

from __future__ import annotations

import enum

import numpy as np

__all__ = ["Stream", "seed_sequence", "stream_rng"]


class Stream(enum.IntEnum):
    """The tag (first spawn key) of each random stream; the values are part of the data format."""

    PLAN = 0
    ACTOR = 1
    ROOM = 2
    MOTION = 3
    NOISE = 4
    TRACK = 5
    LOOK = 6
    LIGHT = 7


def seed_sequence(seed: int, *key: int) -> np.random.SeedSequence:
    """The random stream of ``key`` (tag, actor, session, action, ...) under dataset ``seed``."""
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    return np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key))


def stream_rng(seed: int, *key: int) -> np.random.Generator:
    """A generator on the stream of ``key`` (see :func:`seed_sequence`)."""
    return np.random.default_rng(seed_sequence(seed, *key))
