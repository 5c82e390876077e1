"""A procedural room for the synthetic data: textured floor at y = 0, walls, ceiling, furniture.

Textures are computed from the world hit point (no images): each face has a material index and
each material a kind -- plain, checker, tiles, wood, stripes (wallpaper), mottled (concrete,
carpet: value noise) or bricks -- two colours and a pattern scale. The 2D
texture coordinates of a hit drop the axis its face normal is closest to (floor: (x, z); wall
facing x: (z, y); wall facing z: (x, y)). Layout, sizes, colours and patterns vary with a seed.

World: y up, floor at y = 0. The room is built around an "actor area" (the horizontal bounds of
the motion) which stays free of furniture.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import cast

import numpy as np
import trimesh

from egogeom.synth.appearance import wave_noise

__all__ = [
    "Material",
    "Room",
    "make_room",
    "shade_materials",
    "PLAIN",
    "CHECKER",
    "TILES",
    "WOOD",
    "STRIPES",
    "MOTTLED",
    "BRICKS",
]

PLAIN, CHECKER, TILES, WOOD, STRIPES, MOTTLED, BRICKS = range(7)


@dataclasses.dataclass(frozen=True)
class Material:
    """A procedural surface: ``kind`` (PLAIN, CHECKER, TILES, WOOD, STRIPES, MOTTLED, BRICKS),
    colours (RGB in [0, 1]), pattern ``scale`` in metres (checker square, tile, plank or brick
    width, stripe period, blotch size)."""

    kind: int
    color_a: tuple[float, float, float]
    color_b: tuple[float, float, float]
    scale: float = 0.5


@dataclasses.dataclass(frozen=True, eq=False)
class Room:
    """Static scene geometry.

    Attributes:
        mesh: all room triangles (floor, ceiling, walls, furniture), world coordinates.
        face_material: ``(F,)`` int index into ``materials`` per face.
        materials: the procedural materials.
        light: ``(3,)`` position of the point light (near the ceiling).
        light_colour: RGB of the light (a colour temperature, warm to cool), max 1.
        light_intensity: its strength (1: a fully lit white surface facing it is white).
        ambient: strength of the unshadowed ambient light; ambient_colour: its RGB.
        falloff: distance (m) over which the light's strength halves (inf: none).
    """

    mesh: trimesh.Trimesh
    face_material: np.ndarray
    materials: tuple[Material, ...]
    light: np.ndarray
    light_colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    light_intensity: float = 0.65
    ambient: float = 0.35
    ambient_colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    falloff: float = float("inf")

    def shade(
        self, points: np.ndarray, faces: np.ndarray, footprint: np.ndarray | None = None
    ) -> np.ndarray:
        """``(N, 3)`` albedo in [0, 1] of hits ``points (N, 3)`` on room ``faces (N,)``
        (``footprint (N,)``: pixel size on the surface, m, for anti-aliasing)."""
        return shade_materials(
            points,
            self.face_normals[faces],
            self.face_material[faces],
            self.materials,
            footprint,
        )

    @functools.cached_property
    def face_normals(self) -> np.ndarray:
        """``(F, 3)`` unit face normals of ``mesh`` (float64, computed once)."""
        return np.asarray(self.mesh.face_normals, dtype=np.float64)


def _hash2(i: np.ndarray, j: np.ndarray, salt: int) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per integer cell (i, j)."""
    h = (i.astype(np.int64) * 73856093) ^ (j.astype(np.int64) * 19349663) ^ (salt * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 0xFFFF).astype(np.float64) / 65536.0


def _uv(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``(N, 2)`` planar texture coordinates: drop the axis the normal is closest to."""
    axis = np.abs(normals).argmax(-1)
    # x-facing: (z, y); y-facing: (x, z); z-facing: (x, y) (selections, no gather per element)
    uv = np.empty((len(points), 2), dtype=points.dtype)
    uv[:, 0] = np.where(axis == 0, points[:, 2], points[:, 0])
    uv[:, 1] = np.where(axis == 1, points[:, 2], points[:, 1])
    return uv


def _filtered(sharp: np.ndarray, coverage: float, width: np.ndarray, feature: float) -> np.ndarray:
    """Blends a sharp 0/1 pattern toward its mean ``coverage`` as the pixel ``width`` grows past
    the ``feature`` size (both in pattern units): one ray per pixel would alias it to speckle."""
    alpha = np.clip((width - feature) / (3.0 * feature), 0.0, 1.0)
    return (1.0 - alpha) * sharp + alpha * coverage


def shade_materials(
    points: np.ndarray,
    normals: np.ndarray,
    material: np.ndarray,
    materials: tuple[Material, ...],
    footprint: np.ndarray | None = None,
) -> np.ndarray:
    """Procedural albedo ``(N, 3)`` of hits ``points (N, 3)`` with face ``normals (N, 3)``.

    ``material (N,)`` indexes ``materials``. ``footprint (N,)``: size of the pixel on the surface
    (m); patterns finer than it fade to their mean colour (a cheap box filter against aliasing).
    """
    out = np.zeros((len(points), 3))
    if len(points) == 0:
        return out
    uv = _uv(points, normals)
    foot = np.zeros(len(points)) if footprint is None else np.asarray(footprint, dtype=np.float64)
    for m_id, m in enumerate(materials):
        sel = np.flatnonzero(material == m_id)
        if len(sel) == 0:
            continue
        a, b = np.asarray(m.color_a), np.asarray(m.color_b)
        q = uv[sel] / m.scale
        w = foot[sel] / m.scale
        cell = np.floor(q)
        frac = q - cell
        if m.kind == CHECKER:
            odd = ((cell[:, 0] + cell[:, 1]).astype(np.int64) % 2).astype(np.float64)
            t = _filtered(odd, 0.5, w, 0.3)[:, None]
            col = (1 - t) * a + t * b
        elif m.kind == TILES:
            gw = 0.03
            shade = 0.85 + 0.3 * _hash2(cell[:, 0], cell[:, 1], m_id)[:, None]
            shade = _filtered(shade, 1.0, w[:, None], 0.5)
            grout = np.asarray((np.minimum(frac, 1 - frac) < gw).any(-1), dtype=np.float64)
            t = _filtered(grout, 1 - (1 - 2 * gw) ** 2, w, gw)[:, None]
            col = (1 - t) * a * shade + t * b
        elif m.kind == WOOD:
            # planks of width `scale` along the first coordinate, 4x longer, staggered per row
            row = cell[:, 1]
            along = q[:, 0] / 4.0 + 0.37 * row
            plank = np.floor(along)
            tone = 0.8 + 0.35 * _hash2(plank, row, m_id)
            grain = 0.93 + 0.07 * np.sin(
                2 * np.pi * (frac[:, 1] * 6.0 + 3.0 * _hash2(plank, row, m_id + 7))
            )
            tone = _filtered(tone * grain, 0.975 * 0.93, w, 0.15)[:, None]
            gap = (np.minimum(frac[:, 1], 1 - frac[:, 1]) < 0.02) | (
                np.minimum(along - plank, 1 - along + plank) < 0.005
            )
            t = _filtered(gap.astype(np.float64), 0.05, w, 0.02)[:, None]
            col = (1 - t) * a * tone + t * b
        elif m.kind == STRIPES:  # wallpaper: vertical stripes of width scale / 2
            band = ((q[:, 0] - np.floor(q[:, 0])) < 0.5).astype(np.float64)
            t = _filtered(band, 0.5, w, 0.25)[:, None]
            col = (1 - t) * a + t * b
        elif m.kind == MOTTLED:  # concrete, carpet: two octaves of wave noise
            nz = 0.65 * wave_noise(q, m_id) + 0.35 * wave_noise(q * 3.7, m_id + 11)
            t = _filtered(nz, 0.5, w, 0.15)[:, None]
            col = (1 - t) * a + t * b
        elif m.kind == BRICKS:  # bricks twice as wide as high, staggered rows, mortar b
            row = np.floor(q[:, 1] * 2.0)
            along = q[:, 0] + 0.5 * (row % 2)
            fu, fv = along - np.floor(along), q[:, 1] * 2.0 - row
            shade = 0.85 + 0.3 * _hash2(np.floor(along), row, m_id)[:, None]
            shade = _filtered(shade, 1.0, w[:, None], 0.5)
            mortar = ((np.minimum(fu, 1 - fu) < 0.03) | (np.minimum(fv, 1 - fv) < 0.06)).astype(
                np.float64
            )
            t = _filtered(mortar, 0.18, w, 0.03)[:, None]
            col = (1 - t) * a * shade + t * b
        else:
            col = np.broadcast_to(a, (len(sel), 3))
        out[sel] = col
    return np.clip(out, 0.0, 1.0)


def _box(lo: np.ndarray, hi: np.ndarray) -> trimesh.Trimesh:
    return trimesh.creation.box(bounds=np.stack([lo, hi]))


def _quad(corners: np.ndarray) -> trimesh.Trimesh:
    return trimesh.Trimesh(vertices=corners, faces=[[0, 1, 2], [0, 2, 3]], process=False)


def _kelvin_rgb(rng: np.random.Generator) -> tuple[float, float, float]:
    """A light colour between warm (incandescent) and cool (overcast daylight), max 1."""
    t = rng.uniform(0.0, 1.0)
    warm, cool = np.array([1.0, 0.74, 0.48]), np.array([0.82, 0.9, 1.0])
    r, g, b = warm * (1 - t) + cool * t
    return (float(r), float(g), float(b))


def _table(lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator) -> list[trimesh.Trimesh]:
    """A table (or desk) filling the box lo..hi: a top slab and four legs."""
    top = rng.uniform(0.03, 0.06)
    leg = rng.uniform(0.04, 0.07)
    parts = [_box(np.array([lo[0], hi[1] - top, lo[2]]), hi)]
    for x in (lo[0], hi[0] - leg):
        for z in (lo[2], hi[2] - leg):
            parts.append(_box(np.array([x, 0.0, z]), np.array([x + leg, hi[1] - top, z + leg])))
    return parts


def _shelf(
    lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator, axis: int
) -> list[trimesh.Trimesh]:
    """An open shelf in the box lo..hi: two side panels (across ``axis``) and boards."""
    th = 0.03
    parts = []
    for end in (0, 1):
        a, b = lo.copy(), hi.copy()
        if end == 0:
            b[axis] = lo[axis] + th
        else:
            a[axis] = hi[axis] - th
        parts.append(_box(a, b))
    n = int(rng.integers(2, 6))
    for k in range(n):
        y = lo[1] + (hi[1] - lo[1] - th) * k / max(n - 1, 1)
        parts.append(_box(np.array([lo[0], y, lo[2]]), np.array([hi[0], y + th, hi[2]])))
    return parts


def _chair(lo: np.ndarray, hi: np.ndarray, back_side: int) -> list[trimesh.Trimesh]:
    """A chair in the box lo..hi: seat at mid height, four legs, a back on ``back_side``
    (0: -x, 1: +x, 2: -z, 3: +z)."""
    seat = lo[1] + 0.5 * (hi[1] - lo[1])
    leg = 0.04
    parts = [_box(np.array([lo[0], seat - 0.04, lo[2]]), np.array([hi[0], seat, hi[2]]))]
    for x in (lo[0], hi[0] - leg):
        for z in (lo[2], hi[2] - leg):
            parts.append(_box(np.array([x, 0.0, z]), np.array([x + leg, seat - 0.04, z + leg])))
    a, b = np.array([lo[0], seat, lo[2]]), hi.copy()
    if back_side == 0:
        b[0] = lo[0] + 0.04
    elif back_side == 1:
        a[0] = hi[0] - 0.04
    elif back_side == 2:
        b[2] = lo[2] + 0.04
    else:
        a[2] = hi[2] - 0.04
    parts.append(_box(a, b))
    return parts


def make_room(
    seed: int,
    area: tuple[float, float, float, float] = (-1.5, -1.5, 1.5, 1.5),
    n_furniture: int | tuple[int, int] | None = None,
) -> Room:
    """A random room around the actor ``area`` = (x_min, z_min, x_max, z_max) (metres).

    Walls stand 1.2-2.5 m outside the area, the ceiling at 2.5-3.2 m; ``n_furniture`` pieces
    (an int, a (min, max) range, default 2-6) stand along the walls, never inside the area:
    cabinets (boxes), tables, shelves and chairs; 0-3 posters or a door on the walls, sometimes
    one accent wall. Floors are checker, tiles, wood or mottled (carpet, concrete); walls plain,
    tiles, stripes, mottled or bricks. One point light under the ceiling anywhere in the room,
    of a random colour temperature, strength and falloff, with a tinted ambient light.
    Material indices: 0 floor, 1 walls, 2 ceiling, 3 and up furniture and wall decorations.
    """
    rng = np.random.default_rng(seed)
    x0, z0, x1, z1 = (float(v) for v in area)
    if not (x1 > x0 and z1 > z0):
        raise ValueError(
            f"make_room: area must be (x_min, z_min, x_max, z_max) with min < max, got {area}"
        )
    margin = rng.uniform(1.2, 2.5, size=4)
    wx0, wz0, wx1, wz1 = x0 - margin[0], z0 - margin[1], x1 + margin[2], z1 + margin[3]
    height = rng.uniform(2.5, 3.2)

    def color(lo: float = 0.15, hi: float = 0.95) -> tuple[float, float, float]:
        base = rng.uniform(lo, hi)
        r, g, b = np.clip(base + rng.normal(0, 0.12, 3), 0.02, 1.0)
        return (float(r), float(g), float(b))

    floor_kind = int(rng.choice([CHECKER, TILES, WOOD, WOOD, MOTTLED]))
    if floor_kind == WOOD:
        fa_r, fa_g, fa_b = np.array([0.55, 0.36, 0.2]) * rng.uniform(0.5, 1.4)
        fa = (float(fa_r), float(fa_g), float(fa_b))
        fb = (0.12, 0.08, 0.05)
        fscale = rng.uniform(0.1, 0.25)
    elif floor_kind == MOTTLED:
        fa = color(0.2, 0.8)
        fb_r, fb_g, fb_b = np.clip(np.asarray(fa) * rng.uniform(0.6, 0.9), 0.0, 1.0)
        fb = (float(fb_r), float(fb_g), float(fb_b))
        fscale = rng.uniform(0.05, 0.4)
    else:
        fa, fb = color(0.4, 0.95), color(0.05, 0.5)
        fscale = rng.uniform(0.2, 0.8)

    def wall_material() -> Material:
        kind = int(rng.choice([PLAIN, PLAIN, TILES, STRIPES, MOTTLED, BRICKS]))
        a = color(0.45, 0.95)
        if kind == BRICKS:
            br = np.array([0.62, 0.3, 0.2]) * rng.uniform(0.6, 1.3)
            a = (float(br[0]), float(br[1]), float(br[2]))
            return Material(kind, a, color(0.55, 0.85), float(rng.uniform(0.2, 0.3)))
        b = color(0.3, 0.8)
        scale = {TILES: (0.15, 0.6), STRIPES: (0.05, 0.4), MOTTLED: (0.1, 0.8)}.get(
            kind, (0.3, 1.0)
        )
        return Material(kind, a, b, float(rng.uniform(*scale)))

    materials = [
        Material(floor_kind, fa, fb, float(fscale)),
        wall_material(),
        Material(PLAIN, color(0.7, 1.0), color(0.7, 1.0)),
    ]
    parts: list[trimesh.Trimesh] = []
    mats: list[int] = []

    def add(mesh: trimesh.Trimesh, m: int) -> None:
        parts.append(mesh)
        mats.extend([m] * len(mesh.faces))

    add(_quad(np.array([[wx0, 0, wz0], [wx0, 0, wz1], [wx1, 0, wz1], [wx1, 0, wz0]])), 0)
    add(
        _quad(
            np.array(
                [[wx0, height, wz0], [wx1, height, wz0], [wx1, height, wz1], [wx0, height, wz1]]
            )
        ),
        2,
    )
    accent = int(rng.integers(4)) if rng.random() < 0.35 else -1
    if accent >= 0:
        materials.append(wall_material())
    for k, (a, b) in enumerate(
        (
            ((wx0, wz0), (wx1, wz0)),
            ((wx1, wz0), (wx1, wz1)),
            ((wx1, wz1), (wx0, wz1)),
            ((wx0, wz1), (wx0, wz0)),
        )
    ):
        add(
            _quad(
                np.array(
                    [[a[0], 0, a[1]], [b[0], 0, b[1]], [b[0], height, b[1]], [a[0], height, a[1]]]
                )
            ),
            len(materials) - 1 if k == accent else 1,
        )

    if n_furniture is None:
        n = int(rng.integers(2, 7))
    elif isinstance(n_furniture, tuple):
        n = int(rng.integers(n_furniture[0], n_furniture[1] + 1))
    else:
        n = int(n_furniture)
    for _ in range(n):
        side = int(rng.integers(4))
        kind = int(rng.choice(4, p=[0.4, 0.25, 0.2, 0.15]))  # cabinet, table, shelf, chair
        room_depth = margin[side] - 0.3
        depth = rng.uniform(0.3, max(0.31, min(0.9, room_depth)))
        if kind == 3:
            depth = min(depth, 0.5)
        length = rng.uniform(0.5, 1.8) if kind != 3 else rng.uniform(0.4, 0.55)
        tall = {0: rng.uniform(0.4, 2.0), 1: rng.uniform(0.65, 0.8), 2: rng.uniform(0.8, 2.0)}.get(
            kind, rng.uniform(0.8, 1.0)
        )
        gap = rng.uniform(0.0, max(0.0, room_depth - depth)) if kind in (1, 3) else 0.0
        if side in (0, 2):  # along the x = const walls
            xa = wx0 + gap if side == 0 else wx1 - depth - gap
            zc = rng.uniform(wz0 + length / 2, wz1 - length / 2)
            lo, hi = (
                np.array([xa, 0, zc - length / 2]),
                np.array([xa + depth, tall, zc + length / 2]),
            )
        else:
            za = wz0 + gap if side == 1 else wz1 - depth - gap
            xc = rng.uniform(wx0 + length / 2, wx1 - length / 2)
            lo, hi = (
                np.array([xc - length / 2, 0, za]),
                np.array([xc + length / 2, tall, za + depth]),
            )
        materials.append(
            Material(
                int(rng.choice([PLAIN, PLAIN, CHECKER, WOOD, MOTTLED, STRIPES])),
                color(),
                color(),
                float(rng.uniform(0.1, 0.4)),
            )
        )
        m = len(materials) - 1
        if kind == 1:
            pieces = _table(lo, hi, rng)
        elif kind == 2:
            pieces = _shelf(lo, hi, rng, 2 if side in (0, 2) else 0)
        elif kind == 3:
            pieces = _chair(lo, hi, {0: 0, 2: 1, 1: 2, 3: 3}[side])
        else:
            pieces = [_box(lo, hi)]
        for piece in pieces:
            add(piece, m)

    # posters, pictures and doors: thin boxes just in front of the walls
    for _ in range(int(rng.integers(0, 4))):
        side = int(rng.integers(4))
        door = rng.random() < 0.25
        w, h = (rng.uniform(0.8, 1.0), rng.uniform(1.9, 2.1)) if door else rng.uniform(0.3, 1.2, 2)
        y0 = 0.0 if door else rng.uniform(0.9, max(0.95, height - h - 0.2))
        t = 0.01 if not door else 0.03
        if side in (0, 2):
            x = wx0 if side == 0 else wx1 - t
            zc = rng.uniform(wz0 + w / 2 + 0.05, wz1 - w / 2 - 0.05)
            lo, hi = np.array([x, y0, zc - w / 2]), np.array([x + t, y0 + h, zc + w / 2])
        else:
            z = wz0 if side == 1 else wz1 - t
            xc = rng.uniform(wx0 + w / 2 + 0.05, wx1 - w / 2 - 0.05)
            lo, hi = np.array([xc - w / 2, y0, z]), np.array([xc + w / 2, y0 + h, z + t])
        kind = (
            WOOD
            if door and rng.random() < 0.5
            else int(rng.choice([PLAIN, CHECKER, STRIPES, MOTTLED]))
        )
        materials.append(
            Material(kind, color(0.05, 1.0), color(0.05, 1.0), float(rng.uniform(0.04, 0.3)))
        )
        add(_box(lo, hi), len(materials) - 1)

    # concatenate() is annotated as returning a Geometry; given only Trimesh parts it returns a
    # Trimesh.
    mesh = cast(trimesh.Trimesh, trimesh.util.concatenate(parts))
    light = np.array(
        [rng.uniform(wx0 + 0.3, wx1 - 0.3), height - 0.05, rng.uniform(wz0 + 0.3, wz1 - 0.3)]
    )
    tint = np.clip(1.0 + rng.normal(0.0, 0.05, 3), 0.85, 1.0)
    return Room(
        mesh=mesh,
        face_material=np.asarray(mats, dtype=np.int64),
        materials=tuple(materials),
        light=light,
        light_colour=_kelvin_rgb(rng),
        light_intensity=float(rng.uniform(0.45, 0.9)),
        ambient=float(rng.uniform(0.2, 0.45)),
        ambient_colour=(float(tint[0]), float(tint[1]), float(tint[2])),
        falloff=float(rng.uniform(2.5, 8.0)) if rng.random() < 0.7 else float("inf"),
    )
