"""The plan of a synthetic dataset: every action (:class:`ActionSpec`) in a fixed order, and
the shards (``i % n == k``) that split it between machines."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from egogeom.synth.clips import CLIP_NAMES
from egogeom.synth.motion_augment import UPRIGHT_CLIPS
from egogeom.synth.presets import Preset
from egogeom.synth.seeds import Stream, stream_rng

__all__ = [
    "ActionSpec",
    "actor_digits",
    "sequence_name",
    "plan_dataset",
    "sequence_actions",
    "parse_shard",
    "select_shard",
]


def actor_digits(n_actors: int) -> int:
    """Digits of the actor numbers of a dataset of ``n_actors``: 2 up to 100 actors, else enough
    for the largest, so that the names sort as the numbers do (``actor007`` < ``actor100``)."""
    return max(2, len(str(n_actors - 1)))


def sequence_name(actor: int, session: int, digits: int = 2) -> str:
    """``actor03_seq2`` (``session`` counts from 1; the actor zero-padded to ``digits``)."""
    return f"actor{actor:0{digits}d}_seq{session}"


@dataclasses.dataclass(frozen=True)
class ActionSpec:
    """One action of the plan: ``index`` is its global position (the shard key)."""

    index: int
    actor: int
    session: int
    slot: int
    sequence: str
    name: str
    clips: tuple[str, ...]
    n_frames: int
    upper: str | None = None


def plan_dataset(preset: Preset, seed: int) -> list[ActionSpec]:
    """Every action of the dataset, in a fixed order (actor, session, slot).

    Each action's first clip walks through shuffled rounds of the 15 clips (so every clip is used
    about equally often); further clips (``preset.clips``) and the length (``preset.frames``) are
    drawn at random. An action of upright clips gets, with ``preset.splice_prob``, the upper
    body of another upright clip (``upper``). Folder names: ``<slot>_<clip>-<clip>[+<upper>]``.
    Depends on ``seed``, the preset's size fields and ``splice_prob`` only (not on the
    resolution or the shard).
    """
    rng = stream_rng(seed, Stream.PLAN)
    order: list[str] = []
    specs = []
    i = 0
    for a in range(preset.n_actors):
        for s in range(1, preset.sessions + 1):
            for slot in range(preset.actions):
                if not order:
                    order = [CLIP_NAMES[k] for k in rng.permutation(len(CLIP_NAMES))]
                clips = [order.pop()]
                n_clips = int(rng.integers(preset.clips[0], preset.clips[1] + 1))
                clips += [
                    CLIP_NAMES[int(k)] for k in rng.integers(len(CLIP_NAMES), size=n_clips - 1)
                ]
                n = int(rng.integers(preset.frames[0], preset.frames[1] + 1))
                upper = None
                if preset.splice_prob > 0 and all(c in UPRIGHT_CLIPS for c in clips):
                    donors = [c for c in UPRIGHT_CLIPS if c != clips[0]]
                    pick = int(rng.integers(len(donors)))
                    if rng.random() < preset.splice_prob:
                        upper = donors[pick]
                name = f"{slot:02d}_{'-'.join(clips)}" + (f"+{upper}" if upper else "")
                specs.append(
                    ActionSpec(
                        index=i,
                        actor=a,
                        session=s,
                        slot=slot,
                        sequence=sequence_name(a, s, actor_digits(preset.n_actors)),
                        name=name,
                        clips=tuple(clips),
                        n_frames=n,
                        upper=upper,
                    )
                )
                i += 1
    return specs


def sequence_actions(plan: Sequence[ActionSpec], spec: ActionSpec) -> tuple[ActionSpec, ...]:
    """The actions of ``plan`` in ``spec``'s sequence (same actor and session), in plan order."""
    return tuple(s for s in plan if s.actor == spec.actor and s.session == spec.session)


def parse_shard(text: str) -> tuple[int, int]:
    """``"K/N"`` -> ``(K, N)`` with ``0 <= K < N``."""
    try:
        k_s, n_s = text.split("/")
        k, n = int(k_s), int(n_s)
    except ValueError as err:
        raise ValueError(f"shard: expected K/N (e.g. 0/4), got {text!r}") from err
    if not (n >= 1 and 0 <= k < n):
        raise ValueError(f"shard: expected 0 <= K < N, got {text!r}")
    return k, n


def select_shard(plan: Sequence[ActionSpec], shard: tuple[int, int] = (0, 1)) -> list[ActionSpec]:
    """The actions of shard ``(k, n)``: those whose ``index % n == k``."""
    k, n = shard
    if not (n >= 1 and 0 <= k < n):
        raise ValueError(f"shard: expected (k, n) with 0 <= k < n, got {shard}")
    return [s for s in plan if s.index % n == k]
