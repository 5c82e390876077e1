"""The actors of the synthetic data: body size, proportions and the body mesh's colours.

An :class:`Actor` is a set of parameters (drawn by :func:`sample_actor`); the humanoid they make
is :func:`~egogeom.synth.humanoid.humanoid_model` (whose ``standing_height`` is the actor's
height). The palette colours the tessellated :class:`~egogeom.synth.body.Body` mesh; the rendered
look (skin, hair, patterned garments) is :mod:`egogeom.synth.appearance`.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PARTS", "Actor", "sample_actor"]

#: Clothing parts an :class:`Actor` palette colours, in palette order.
PARTS: tuple[str, ...] = ("skin", "hair", "top", "sleeve", "forearm", "bottom", "shin", "shoes")

_SKIN_TONES = np.array(
    [
        [0.96, 0.80, 0.69],
        [0.89, 0.69, 0.56],
        [0.78, 0.57, 0.44],
        [0.60, 0.42, 0.30],
        [0.42, 0.28, 0.20],
        [0.30, 0.20, 0.14],
    ]
)
_HAIR_TONES = np.array(
    [
        [0.08, 0.06, 0.05],
        [0.25, 0.16, 0.09],
        [0.50, 0.35, 0.20],
        [0.80, 0.68, 0.45],
        [0.55, 0.55, 0.55],
    ]
)

_DEFAULT_PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.89, 0.69, 0.56),  # skin
    (0.25, 0.16, 0.09),  # hair
    (0.20, 0.35, 0.65),  # top
    (0.20, 0.35, 0.65),  # sleeve
    (0.89, 0.69, 0.56),  # forearm (short sleeves)
    (0.15, 0.15, 0.20),  # bottom
    (0.15, 0.15, 0.20),  # shin (long trousers)
    (0.10, 0.10, 0.10),  # shoes
)


@dataclass(frozen=True)
class Actor:
    """One synthetic person: body size, proportions and clothing colours.

    ``scale`` multiplies the whole body (1.0 = the shipped humanoid, 1.62 m tall). ``leg``,
    ``arm``, ``torso`` stretch those segments' lengths, ``width`` the hip and shoulder spacing,
    ``girth`` every radius and the boxes' thickness. ``palette`` holds one RGB colour in [0, 1]
    per entry of :data:`PARTS`; ``seed`` drives anything else per actor (e.g. head motion style).
    """

    id: int = 0
    scale: float = 1.0
    leg: float = 1.0
    arm: float = 1.0
    torso: float = 1.0
    width: float = 1.0
    girth: float = 1.0
    palette: tuple[tuple[float, float, float], ...] = _DEFAULT_PALETTE
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("scale", "leg", "arm", "torso", "width", "girth"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0.3 < value < 3.0):
                raise ValueError(
                    f"Actor.{name}: expected a finite factor in (0.3, 3), got {value!r}"
                )
        if len(self.palette) != len(PARTS) or any(len(c) != 3 for c in self.palette):
            raise ValueError(
                f"Actor.palette: expected {len(PARTS)} RGB triples ({', '.join(PARTS)}), "
                f"got {self.palette!r}"
            )

    def colour(self, part: str) -> tuple[float, float, float]:
        """RGB in [0, 1] of a clothing part (one of :data:`PARTS`)."""
        return self.palette[PARTS.index(part)]


def _random_colour(rng: np.random.Generator) -> tuple[float, float, float]:
    # Clothing: mostly muted colours, some saturated, never pure black/white (shading needs range).
    h = rng.uniform(0.0, 1.0)
    s = rng.choice([rng.uniform(0.05, 0.25), rng.uniform(0.35, 0.8)])
    v = rng.uniform(0.2, 0.85)
    r, g, b = colorsys.hsv_to_rgb(h, s, v)
    return (float(r), float(g), float(b))


def sample_actor(rng: np.random.Generator | int, actor_id: int) -> Actor:
    """Draws a random actor: scale in [0.85, 1.15], proportions within ±6 %, clothing colours.

    ``rng`` is a ``numpy.random.Generator`` (or an int seed). The same generator state and id
    give the same actor.
    """
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    scale = float(rng.uniform(0.85, 1.15))
    leg, arm, torso = (float(v) for v in rng.uniform(0.94, 1.06, size=3))
    width = float(rng.uniform(0.95, 1.08))
    girth = float(rng.uniform(0.9, 1.15))
    skin_r, skin_g, skin_b = np.clip(
        _SKIN_TONES[rng.integers(len(_SKIN_TONES))] * rng.uniform(0.95, 1.05), 0.0, 1.0
    )
    skin = (float(skin_r), float(skin_g), float(skin_b))
    hair_r, hair_g, hair_b = _HAIR_TONES[rng.integers(len(_HAIR_TONES))]
    hair = (float(hair_r), float(hair_g), float(hair_b))
    top = _random_colour(rng)
    bottom = _random_colour(rng)
    shoes = _random_colour(rng)
    short_sleeves = bool(rng.random() < 0.5)
    sleeveless = bool(rng.random() < 0.15)
    shorts = bool(rng.random() < 0.3)
    palette = (
        skin,
        hair,
        top,
        skin if sleeveless else top,
        skin if (short_sleeves or sleeveless) else top,
        bottom,
        skin if shorts else bottom,
        shoes,
    )
    return Actor(
        id=int(actor_id),
        scale=scale,
        leg=leg,
        arm=arm,
        torso=torso,
        width=width,
        girth=girth,
        palette=palette,
        seed=int(rng.integers(2**31 - 1)),
    )
