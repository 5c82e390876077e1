"""How a synthetic actor looks: skin, hair, clothes with procedural patterns, shoes.

An :class:`Outfit` is drawn per actor (:func:`sample_outfit`) and evaluated at every ray hit on
the body (:func:`body_albedo`), from the hit point in its link's frame, so patterns are painted
on the body and move with it (no texture images, nothing in world coordinates):

* **skin**: a continuous tone from very light to very dark with a warm/cool undertone;
* **hair**: a colour (black, browns, blonde, red, grey, dyed) and a style: bald, short, medium,
  long (extra solids hanging behind the head and beside the face) or a bun;
* **top** and **bottom** garments (:class:`Garment`): plain, stripes (horizontal, vertical or
  diagonal), checks, a blotchy print (value noise) or dots, two colours, a random scale; the
  top's **sleeves** cover a fraction of the arm (0: sleeveless, 1: to the wrist), the bottom's
  legs a fraction of the leg (shorts to full length); the waistline height and an optional belt;
* **shoes** (rarely barefoot).

Pattern coordinates on a link: the height along the link's +y axis (the limb or spine axis) and
the arc length around it, in metres; a pattern finer than the pixel's footprint fades to its
mean colour (one ray per pixel would alias it into speckle).
"""

from __future__ import annotations

import colorsys
import dataclasses
import functools
import math

import numpy as np

from egogeom.synth.humanoid import LINK_NAMES, HumanoidModel
from egogeom.synth.shapes import SPHERE, BodyShapes
from egogeom.synth.urdf import Primitive

__all__ = [
    "PLAIN",
    "STRIPES",
    "CHECKS",
    "PRINT",
    "DOTS",
    "PATTERN_NAMES",
    "HAIR_STYLES",
    "Garment",
    "Outfit",
    "LookOptions",
    "sample_outfit",
    "skin_tone",
    "hair_pieces",
    "body_albedo",
    "value_noise",
    "wave_noise",
    "filtered",
]

PLAIN, STRIPES, CHECKS, PRINT, DOTS = range(5)
PATTERN_NAMES = ("plain", "stripes", "checks", "print", "dots")
#: Hair styles, in :attr:`Outfit.hair_style` order.
HAIR_STYLES = ("bald", "short", "medium", "long", "bun")

RGB = tuple[float, float, float]

# light to very dark skin, sampled continuously along this ramp
_SKIN_RAMP = np.array(
    [
        [0.98, 0.86, 0.77],
        [0.93, 0.75, 0.63],
        [0.84, 0.62, 0.48],
        [0.70, 0.49, 0.35],
        [0.53, 0.35, 0.24],
        [0.38, 0.25, 0.16],
        [0.24, 0.15, 0.10],
    ]
)
_HAIR = (
    ((0.05, 0.04, 0.04), 0.30),  # black
    ((0.16, 0.10, 0.06), 0.22),  # dark brown
    ((0.35, 0.22, 0.12), 0.16),  # brown
    ((0.72, 0.58, 0.36), 0.10),  # blonde
    ((0.50, 0.22, 0.10), 0.06),  # red
    ((0.62, 0.62, 0.60), 0.08),  # grey
    ((0.90, 0.90, 0.88), 0.03),  # white
)


@dataclasses.dataclass(frozen=True)
class Garment:
    """A procedural fabric: ``pattern`` (PLAIN, STRIPES, CHECKS, PRINT, DOTS), two colours,
    ``scale`` (m: stripe period, check size, blotch size, dot spacing), ``angle`` (radians,
    stripes: 0 horizontal rings, pi/2 vertical), ``duty`` (share of colour b in a period),
    ``salt`` (the print's noise)."""

    pattern: int = PLAIN
    color_a: RGB = (0.2, 0.35, 0.65)
    color_b: RGB = (0.9, 0.9, 0.9)
    scale: float = 0.06
    angle: float = 0.0
    duty: float = 0.5
    salt: int = 0


@dataclasses.dataclass(frozen=True)
class Outfit:
    """Everything an actor's body surface shows (see the module docstring).

    ``sleeve``: share of the arm (shoulder to wrist) the top covers; ``trouser``: share of the
    leg (hip to ankle) the bottom covers; ``waist``: height (m) above the pelvis link's origin
    where the top ends; ``belt``: a belt colour or None; ``shoes``: None for bare feet.
    """

    skin: RGB = (0.89, 0.69, 0.56)
    hair: RGB = (0.16, 0.10, 0.06)
    hair_style: int = 1
    top: Garment = Garment()
    bottom: Garment = Garment(color_a=(0.15, 0.15, 0.2))
    sleeve: float = 0.4
    trouser: float = 1.0
    waist: float = 0.1
    belt: RGB | None = None
    shoes: RGB | None = (0.1, 0.1, 0.1)


@dataclasses.dataclass(frozen=True)
class LookOptions:
    """How widely :func:`sample_outfit` draws (the generator's ``Preset`` fields of the same
    names): ``pattern_prob`` share of patterned garments; ``sleeve`` and ``trouser`` (min, max)
    coverage ranges; ``skin_tone`` (min, max) along the light-to-dark ramp (0..1);
    ``hair_styles`` whether styles other than short are drawn."""

    pattern_prob: float = 0.75
    sleeve: tuple[float, float] = (0.0, 1.0)
    trouser: tuple[float, float] = (0.25, 1.0)
    skin_tone: tuple[float, float] = (0.0, 1.0)
    hair_styles: bool = True


def skin_tone(t: float, undertone: float = 0.0) -> RGB:
    """Skin colour at ``t`` in [0, 1] along the light (0) to very dark (1) ramp; ``undertone``
    (about -1..1) shifts it warmer (+) or cooler (-)."""
    x = float(np.clip(t, 0.0, 1.0)) * (len(_SKIN_RAMP) - 1)
    i = min(int(x), len(_SKIN_RAMP) - 2)
    c = _SKIN_RAMP[i] * (1 - (x - i)) + _SKIN_RAMP[i + 1] * (x - i)
    c = c * np.array([1.0 + 0.05 * undertone, 1.0, 1.0 - 0.07 * undertone])
    r, g, b = np.clip(c, 0.0, 1.0)
    return (float(r), float(g), float(b))


def _colour(rng: np.random.Generator) -> RGB:
    h = rng.uniform(0.0, 1.0)
    s = rng.choice([rng.uniform(0.05, 0.25), rng.uniform(0.35, 0.9)])
    v = rng.uniform(0.15, 0.9)
    r, g, b = colorsys.hsv_to_rgb(h, s, v)
    return (float(r), float(g), float(b))


def _second_colour(rng: np.random.Generator, a: RGB) -> RGB:
    """A colour that reads against ``a``: another hue or a lighter/darker shade."""
    if rng.random() < 0.5:
        return _colour(rng)
    h, s, v = colorsys.rgb_to_hsv(*a)
    v2 = v + (0.35 if v < 0.5 else -0.35) * rng.uniform(0.7, 1.3)
    r, g, b = colorsys.hsv_to_rgb(h, s * rng.uniform(0.3, 1.0), float(np.clip(v2, 0.05, 0.95)))
    return (float(r), float(g), float(b))


def _garment(rng: np.random.Generator, pattern_prob: float) -> Garment:
    a = _colour(rng)
    b = _second_colour(rng, a)
    if rng.random() >= pattern_prob:
        return Garment(PLAIN, a, b, salt=int(rng.integers(2**31 - 1)))
    kind = int(rng.choice([STRIPES, CHECKS, PRINT, DOTS], p=[0.35, 0.25, 0.25, 0.15]))
    scale = {
        STRIPES: rng.uniform(0.015, 0.12),
        CHECKS: rng.uniform(0.025, 0.15),
        PRINT: rng.uniform(0.02, 0.12),
        DOTS: rng.uniform(0.02, 0.07),
    }[kind]
    u = rng.random()
    angle = 0.0 if u < 0.5 else (math.pi / 2 if u < 0.75 else rng.uniform(-1.2, 1.2))
    duty = rng.uniform(0.2, 0.6) if kind != DOTS else rng.uniform(0.25, 0.45)
    return Garment(
        kind, a, b, float(scale), float(angle), float(duty), int(rng.integers(2**31 - 1))
    )


def sample_outfit(rng: np.random.Generator, options: LookOptions | None = None) -> Outfit:
    """Draws an outfit (see the module docstring); ``options`` widen or narrow the ranges."""
    o = options or LookOptions()
    skin = skin_tone(rng.uniform(*o.skin_tone), float(np.clip(rng.normal(0.0, 0.6), -1.5, 1.5)))
    w = np.array([p for _, p in _HAIR])
    if rng.random() < 0.04:  # dyed
        hair = _colour(rng)
    else:
        base = np.asarray(_HAIR[int(rng.choice(len(_HAIR), p=w / w.sum()))][0])
        r, g, b = np.clip(base * rng.uniform(0.85, 1.15), 0.0, 1.0)
        hair = (float(r), float(g), float(b))
    style = (
        int(rng.choice(len(HAIR_STYLES), p=[0.12, 0.33, 0.22, 0.2, 0.13])) if o.hair_styles else 1
    )
    top = _garment(rng, o.pattern_prob)
    bottom = _garment(rng, o.pattern_prob)
    sleeve = float(rng.uniform(*o.sleeve))
    trouser = float(rng.uniform(*o.trouser))
    waist = float(rng.uniform(0.04, 0.16))
    belt = _colour(rng) if rng.random() < 0.3 else None
    shoes = _colour(rng) if rng.random() < 0.95 else None
    return Outfit(skin, hair, style, top, bottom, sleeve, trouser, waist, belt, shoes)


# ----------------------------------------------------------------------------------- geometry
def hair_pieces(model: HumanoidModel, outfit: Outfit) -> tuple[Primitive, ...]:
    """Solids the hair style adds to the head (in the ``neck`` link): long hair hangs behind the
    head and beside the face, a bun sits at the back; other styles add none."""
    c = np.asarray(model.head_centre)
    r = model.head_radius
    y_axis = ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0))  # capsule along link +y

    def at(off: tuple[float, float, float]) -> tuple[float, float, float]:
        x, y, z = c + r * np.asarray(off)
        return (float(x), float(y), float(z))

    style = HAIR_STYLES[outfit.hair_style]
    if style == "long":
        return (
            Primitive(
                "neck",
                "capsule",
                at((-0.55, -0.75, 0.0)),
                y_axis,
                0.62 * r,
                0.7 * r,
                name="hair_back",
            ),
            Primitive(
                "neck",
                "capsule",
                at((-0.05, -0.85, 0.82)),
                y_axis,
                0.2 * r,
                0.55 * r,
                name="hair_right",
            ),
            Primitive(
                "neck",
                "capsule",
                at((-0.05, -0.85, -0.82)),
                y_axis,
                0.2 * r,
                0.55 * r,
                name="hair_left",
            ),
        )
    if style == "bun":
        return (
            Primitive("neck", "sphere", at((-0.78, 0.5, 0.0)), radius=0.4 * r, name="hair_bun"),
        )
    return ()


# ----------------------------------------------------------------------------------- patterns
def _hash3(i: np.ndarray, j: np.ndarray, k: np.ndarray, salt: int) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per integer lattice point."""
    h = (
        (i.astype(np.int64) * 73856093)
        ^ (j.astype(np.int64) * 19349663)
        ^ (k.astype(np.int64) * 83492791)
        ^ (int(salt) * 2654435761 % (2**31))
    )
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 0xFFFF).astype(np.float64) / 65536.0


def value_noise(p: np.ndarray, salt: int) -> np.ndarray:
    """(N,) smooth value noise in [0, 1] of points ``p`` (N, 3) (unit lattice)."""
    f = np.floor(p)
    u = p - f
    u = u * u * (3.0 - 2.0 * u)
    i, j, k = (f[:, n].astype(np.int64) for n in range(3))
    out = np.zeros(len(p))
    for dx in (0, 1):
        wx = u[:, 0] if dx else 1.0 - u[:, 0]
        for dy in (0, 1):
            wy = u[:, 1] if dy else 1.0 - u[:, 1]
            for dz in (0, 1):
                wz = u[:, 2] if dz else 1.0 - u[:, 2]
                out += wx * wy * wz * _hash3(i + dx, j + dy, k + dz, salt)
    return out


@functools.lru_cache(maxsize=4096)
def _waves(salt: int, dims: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(int(salt) % (2**63))
    k = rng.normal(size=(4, dims))
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    k *= (2.0 * np.pi * rng.uniform(0.7, 1.4, size=4))[:, None]
    return k, rng.uniform(0.0, 2.0 * np.pi, size=4)


def wave_noise(p: np.ndarray, salt: int) -> np.ndarray:
    """(N,) smooth blotchy noise in [0, 1] of points ``p`` (N, D) (features about 1 unit): four
    plane waves of random directions, wavelengths and phases (from ``salt``), summed. Cheaper
    than lattice noise and as good for prints, carpet and concrete."""
    k, phase = _waves(int(salt), p.shape[1])
    # float32: numpy's vectorised sin (the pattern needs no more precision)
    arg = p.astype(np.float32) @ k.T.astype(np.float32) + phase.astype(np.float32)
    return 0.5 + 0.125 * np.sin(arg).sum(axis=-1, dtype=np.float64)


def filtered(sharp: np.ndarray, mean: float, width: np.ndarray, feature: float) -> np.ndarray:
    """Blends a sharp pattern toward its ``mean`` as the pixel ``width`` grows past the
    ``feature`` size (both in pattern units)."""
    alpha = np.clip((width - feature) / (3.0 * feature), 0.0, 1.0)
    return (1.0 - alpha) * sharp + alpha * mean


def garment_albedo(
    g: Garment, h: np.ndarray, arc: np.ndarray, p: np.ndarray, footprint: np.ndarray
) -> np.ndarray:
    """(N, 3) colour of garment ``g`` at surface coordinates ``h`` (height), ``arc`` (around),
    link-frame points ``p`` (N, 3), pixel ``footprint`` (N,) (all metres)."""
    a, b = np.asarray(g.color_a), np.asarray(g.color_b)
    w = footprint / g.scale
    if g.pattern == STRIPES:
        s = (h * math.cos(g.angle) + arc * math.sin(g.angle)) / g.scale
        frac = s - np.floor(s)
        t = filtered((frac < g.duty).astype(np.float64), g.duty, w, 0.5 * min(g.duty, 1 - g.duty))
    elif g.pattern == CHECKS:
        # a gingham: two stripe sets crossing, colour b where both (full) or one (half) cover
        u, v = h / g.scale, arc / g.scale
        su = ((u - np.floor(u)) < 0.5).astype(np.float64)
        sv = ((v - np.floor(v)) < 0.5).astype(np.float64)
        t = filtered(0.5 * (su + sv), 0.5, w, 0.25)
    elif g.pattern == PRINT:
        n = wave_noise(p / g.scale, g.salt)
        sharp = np.clip((n - (1.0 - g.duty) * 0.5 - 0.25) / 0.06, 0.0, 1.0)
        t = filtered(sharp, float(g.duty), w, 0.3)
    elif g.pattern == DOTS:
        u, v = h / g.scale, arc / g.scale
        row = np.floor(v)
        u = u + 0.5 * (row % 2)  # staggered rows
        du, dv = u - np.floor(u) - 0.5, v - row - 0.5
        sharp = ((du * du + dv * dv) < (0.5 * g.duty) ** 2).astype(np.float64)
        t = filtered(sharp, math.pi * (0.5 * g.duty) ** 2, w, 0.5 * g.duty)
    else:
        return np.broadcast_to(a, (len(h), 3)).copy()
    return (1.0 - t)[:, None] * a + t[:, None] * b


# link groups and their chain offsets (metres along the limb from its top) -------------------
_ARM = {"right_shoulder": 0, "left_shoulder": 0, "right_elbow": 1, "left_elbow": 1}
_LEG = {"right_hip": 0, "left_hip": 0, "right_knee": 1, "left_knee": 1}


def _segments(model: HumanoidModel) -> dict[str, float]:
    def length(j: str) -> float:
        return float(np.linalg.norm(model.joint(j).origin))

    return {
        "upper_arm": length("right_elbow"),
        "forearm": length("right_wrist"),
        "thigh": length("right_knee"),
        "shin": length("right_ankle"),
        "chest_y": float(model.joint("chest").origin[1]),
    }


def body_albedo(
    outfit: Outfit,
    model: HumanoidModel,
    shapes: BodyShapes,
    prim: np.ndarray,
    link_point: np.ndarray,
    footprint: np.ndarray,
) -> np.ndarray:
    """(N, 3) albedo in [0, 1] of body hits.

    ``prim`` (N,) index of the primitive hit in ``shapes``, ``link_point`` (N, 3) the hit in
    that primitive's link frame, ``footprint`` (N,) the pixel's size on the surface (m).
    """
    n = len(prim)
    out = np.zeros((n, 3))
    if n == 0:
        return out
    seg = _segments(model)
    link = shapes.link[prim]
    x, y, z = link_point[:, 0], link_point[:, 1], link_point[:, 2]
    out[:] = np.asarray(outfit.skin)
    # name tests once per primitive, gathered per hit (not string comparisons per hit)
    names = np.asarray(shapes.names).astype(str)
    is_hair_piece = np.char.startswith(names, "hair_")[prim]
    is_pelvis = (names == "pelvis")[prim]
    is_neck = (names == "neck")[prim]
    # garment coordinates: height along the link's +y, arc length around it
    ang = np.arctan2(z, x)
    L = {name: i for i, name in enumerate(LINK_NAMES)}

    def paint(sel: np.ndarray, g: Garment, h: np.ndarray, r0: float) -> None:
        idx = np.flatnonzero(sel)
        if len(idx):
            out[idx] = garment_albedo(g, h[idx], ang[idx] * r0, link_point[idx], footprint[idx])

    # torso
    chest = link == L["chest"]
    root = link == L["root"]
    top_on_root = root & (y > outfit.waist) & ~is_pelvis
    paint(chest, outfit.top, y + seg["chest_y"], 0.1)
    paint(top_on_root, outfit.top, y, 0.1)
    paint(root & ~top_on_root, outfit.bottom, y, 0.1)
    if outfit.belt is not None:
        out[root & (np.abs(y - outfit.waist) < 0.012)] = outfit.belt
    # arms: the sleeve covers the top `sleeve` share from the shoulder
    arm_len = seg["upper_arm"] + seg["forearm"]
    for name, k in _ARM.items():
        sel = link == L[name]
        along = -y + (seg["upper_arm"] if k else 0.0)
        paint(sel & (along < outfit.sleeve * arm_len), outfit.top, -along, 0.045)
    leg_len = seg["thigh"] + seg["shin"]
    for name, k in _LEG.items():
        sel = link == L[name]
        along = -y + (seg["thigh"] if k else 0.0)
        paint(sel & (along < outfit.trouser * leg_len), outfit.bottom, -along, 0.055)
    feet = (link == L["right_ankle"]) | (link == L["left_ankle"])
    if outfit.shoes is not None:
        out[feet] = outfit.shoes
    # hair: the hair pieces, and the part of the head sphere the style covers
    out[is_hair_piece] = outfit.hair
    head = (link == L["neck"]) & (shapes.kind[prim] == SPHERE) & is_neck
    if outfit.hair_style != 0:
        hc = np.asarray(model.head_centre)
        q = (link_point - hc) / model.head_radius
        on_sphere = head & (np.linalg.norm(q, axis=-1) > 0.8)
        style = HAIR_STYLES[outfit.hair_style]
        front, side, back = {
            "short": (0.2, 0.05, -0.45),
            "medium": (0.3, -0.25, -0.7),
            "long": (0.3, -0.35, -1.0),
            "bun": (0.25, 0.0, -0.5),
        }[style]
        qx, qy = q[:, 0], q[:, 1]
        line = side + (back - side) * np.clip((0.35 - qx) / 1.35, 0.0, 1.0)
        hair = (qy > front) | ((qx < 0.35) & (qy > line))
        face = (qx > 0.45) & (qy < 0.7)
        out[on_sphere & hair & ~face] = outfit.hair
    return np.clip(out, 0.0, 1.0)
