"""How large a synthetic dataset is and how it looks: :class:`Preset` and :data:`PRESETS`."""

from __future__ import annotations

import dataclasses
from typing import Any

__all__ = ["FPS", "Preset", "PRESETS", "get_preset"]

#: Frame rate of every synthetic action (frames per second), as the FRAME dataset's 30 fps videos.
FPS = 30.0


@dataclasses.dataclass(frozen=True)
class Preset:
    """How large a synthetic dataset is and how it looks.

    ``n_actors`` x ``sessions`` sequences (``actorNN_seqK``, K from 1), ``actions`` actions per
    sequence, each of ``frames`` = (min, max) frames (drawn uniformly), concatenating ``clips`` =
    (min, max) DeepMimic clips; square images of ``resolution`` pixels; ``fov_deg`` the fisheyes'
    field of view; sensor ``noise_std`` (grey levels) and ``vignetting``; ``min_clearance`` (m):
    the least distance between a camera centre and the body a motion must keep (else it is drawn
    again).

    Looks (per actor, see :mod:`egogeom.synth.appearance`): ``pattern_prob`` share of garments
    with a pattern (stripes, checks, prints, dots; else plain); ``sleeve`` (min, max) share of
    the arm the top covers (0 sleeveless, 1 long); ``trouser`` (min, max) share of the leg the
    bottom covers (0.25 shorts, 1 full length); ``skin_tone`` (min, max) along the light (0) to
    very dark (1) ramp; ``hair_styles``: bald/short/medium/long/bun (False: all short).
    Light and camera (per action, smooth over its frames): ``light_jitter`` std of the light's
    log intensity; ``exposure_jitter`` std of the log exposure (per action, half of it drifting
    within the action); ``white_balance`` std of the log red and blue gains. Rooms (per
    sequence, :func:`~egogeom.synth.scene.make_room`): ``furniture`` (min, max) pieces.
    Motion (per action, :func:`~egogeom.synth.motion.make_motion`): ``splice_prob`` share of
    actions of upright clips whose spine, head and arms come from another upright clip;
    ``perturb_deg`` std of smooth per-joint angle changes; ``turn_deg`` std (degrees per
    second) of the heading's smooth change along the action (curved walks, turns).
    """

    name: str
    n_actors: int
    sessions: int
    actions: int
    frames: tuple[int, int]
    resolution: int
    clips: tuple[int, int] = (1, 3)
    fps: float = FPS
    fov_deg: float = 190.0
    jpeg_quality: int = 90
    noise_std: float = 2.0
    vignetting: float = 0.25
    min_clearance: float = 0.01
    pattern_prob: float = 0.75
    sleeve: tuple[float, float] = (0.0, 1.0)
    trouser: tuple[float, float] = (0.25, 1.0)
    skin_tone: tuple[float, float] = (0.0, 1.0)
    hair_styles: bool = True
    light_jitter: float = 0.15
    exposure_jitter: float = 0.2
    white_balance: float = 0.06
    furniture: tuple[int, int] = (3, 9)
    splice_prob: float = 0.6
    perturb_deg: float = 8.0
    turn_deg: float = 25.0

    def __post_init__(self) -> None:
        for name in ("n_actors", "sessions", "actions", "resolution"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"Preset.{name}: expected an integer >= 1, got {v!r}")
        for name in ("frames", "clips"):
            lo, hi = getattr(self, name)
            if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi):
                raise ValueError(
                    f"Preset.{name}: expected (min, max) integers, 1 <= min <= max, got {(lo, hi)}"
                )
        if self.frames[0] < 2:
            raise ValueError(f"Preset.frames: actions need at least 2 frames, got {self.frames}")
        if self.n_actors > 10_000:
            raise ValueError(f"Preset.n_actors: at most 10000, got {self.n_actors}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"Preset.jpeg_quality: expected 1..100, got {self.jpeg_quality}")
        for name in ("sleeve", "trouser", "skin_tone"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi <= 1.0:
                raise ValueError(
                    f"Preset.{name}: expected (min, max) with 0 <= min <= max <= 1, got {(lo, hi)}"
                )
        if not 0.0 <= self.perturb_deg <= 30.0:
            raise ValueError(f"Preset.perturb_deg: expected 0..30, got {self.perturb_deg!r}")
        if not 0.0 <= self.turn_deg <= 180.0:
            raise ValueError(f"Preset.turn_deg: expected 0..180, got {self.turn_deg!r}")
        for name in ("pattern_prob", "splice_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"Preset.{name}: expected 0..1, got {getattr(self, name)!r}")
        for name in ("light_jitter", "exposure_jitter", "white_balance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"Preset.{name}: expected a std in [0, 1], got {v!r}")
        lo, hi = self.furniture
        if not (isinstance(lo, int) and isinstance(hi, int) and 0 <= lo <= hi <= 20):
            raise ValueError(
                f"Preset.furniture: expected (min, max), 0 <= min <= max <= 20, got {(lo, hi)}"
            )

    @property
    def n_sequences(self) -> int:
        return self.n_actors * self.sessions

    @property
    def n_actions(self) -> int:
        return self.n_sequences * self.actions

    def to_dict(self) -> dict[str, Any]:
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }


#: ``tiny``: CI (360 frames, 64 px, seconds); ``small``: CPU experiments (14 actors x 2 sessions,
#: ~10k frames, 128 px); ``paper``: FRAME-like (256 px, 20 actors x 3 sessions, ~90k frames).
PRESETS: dict[str, Preset] = {
    "tiny": Preset(
        "tiny", n_actors=3, sessions=1, actions=2, frames=(60, 60), resolution=64, clips=(1, 2)
    ),
    "small": Preset("small", n_actors=14, sessions=2, actions=3, frames=(100, 140), resolution=128),
    "paper": Preset("paper", n_actors=20, sessions=3, actions=5, frames=(200, 400), resolution=256),
}


def get_preset(name: str | Preset, **overrides: Any) -> Preset:
    """A preset by name (see :data:`PRESETS`) with fields replaced by ``overrides`` (None: keep)."""
    if isinstance(name, Preset):
        base = name
    else:
        if name not in PRESETS:
            raise ValueError(f"preset: expected one of {', '.join(PRESETS)}, got {name!r}")
        base = PRESETS[name]
    changes = {k: v for k, v in overrides.items() if v is not None}
    for k in ("frames", "clips", "furniture", "sleeve", "trouser", "skin_tone"):
        if k in changes and isinstance(changes[k], (int, float)):
            changes[k] = (changes[k], changes[k])
        elif k in changes:
            changes[k] = tuple(changes[k])
    return dataclasses.replace(base, **changes) if changes else base
