"""A procedural room for the synthetic data: textured floor at y = 0, walls, ceiling, furniture.

Textures are computed from the world hit point (no images): each face has a material index and
each material a kind -- plain, checker, tiles or wood -- two colours and a pattern scale. The 2D
texture coordinates of a hit drop the axis its face normal is closest to (floor: (x, z); wall
facing x: (z, y); wall facing z: (x, y)). Layout, sizes, colours and patterns vary with a seed.

World: y up, floor at y = 0. The room is built around an "actor area" (the horizontal bounds of
the motion) which stays free of furniture.
"""

from __future__ import annotations

import dataclasses
from typing import cast

import numpy as np
import trimesh

__all__ = ["Material", "Room", "make_room", "shade_materials", "PLAIN", "CHECKER", "TILES", "WOOD"]

PLAIN, CHECKER, TILES, WOOD = 0, 1, 2, 3


@dataclasses.dataclass(frozen=True)
class Material:
    """A procedural surface: ``kind`` (PLAIN, CHECKER, TILES, WOOD), colours (RGB in [0, 1]),
    pattern ``scale`` in metres (checker square, tile or plank width)."""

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
    """

    mesh: trimesh.Trimesh
    face_material: np.ndarray
    materials: tuple[Material, ...]
    light: np.ndarray

    def shade(
        self, points: np.ndarray, faces: np.ndarray, footprint: np.ndarray | None = None
    ) -> np.ndarray:
        """``(N, 3)`` albedo in [0, 1] of hits ``points (N, 3)`` on room ``faces (N,)``
        (``footprint (N,)``: pixel size on the surface, m, for anti-aliasing)."""
        return shade_materials(
            points,
            self.mesh.face_normals[faces],
            self.face_material[faces],
            self.materials,
            footprint,
        )


def _hash2(i: np.ndarray, j: np.ndarray, salt: int) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per integer cell (i, j)."""
    h = (i.astype(np.int64) * 73856093) ^ (j.astype(np.int64) * 19349663) ^ (salt * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 0xFFFF).astype(np.float64) / 65536.0


def _uv(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """``(N, 2)`` planar texture coordinates: drop the axis the normal is closest to."""
    axis = np.abs(normals).argmax(-1)
    keep = np.array([[2, 1], [0, 2], [0, 1]])[
        axis
    ]  # x-facing: (z, y); y-facing: (x, z); z-facing: (x, y)
    return np.take_along_axis(points, keep, -1)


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
        else:
            col = np.broadcast_to(a, (len(sel), 3))
        out[sel] = col
    return np.clip(out, 0.0, 1.0)


def _box(lo: np.ndarray, hi: np.ndarray) -> trimesh.Trimesh:
    return trimesh.creation.box(bounds=np.stack([lo, hi]))


def _quad(corners: np.ndarray) -> trimesh.Trimesh:
    return trimesh.Trimesh(vertices=corners, faces=[[0, 1, 2], [0, 2, 3]], process=False)


def make_room(
    seed: int,
    area: tuple[float, float, float, float] = (-1.5, -1.5, 1.5, 1.5),
    n_furniture: int | None = None,
) -> Room:
    """A random room around the actor ``area`` = (x_min, z_min, x_max, z_max) (metres).

    Walls stand 1.2-2.5 m outside the area, the ceiling at 2.5-3.2 m; up to ``n_furniture``
    boxes (default: 2-6 at random) stand along the walls, never inside the area.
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

    floor_kind = int(rng.choice([CHECKER, TILES, WOOD]))
    if floor_kind == WOOD:
        fa_r, fa_g, fa_b = np.array([0.55, 0.36, 0.2]) * rng.uniform(0.6, 1.3)
        fa = (float(fa_r), float(fa_g), float(fa_b))
        fb = (0.12, 0.08, 0.05)
        fscale = rng.uniform(0.12, 0.22)
    else:
        fa, fb = color(0.4, 0.95), color(0.05, 0.5)
        fscale = rng.uniform(0.25, 0.7)
    materials = [
        Material(floor_kind, fa, fb, float(fscale)),
        Material(
            int(rng.choice([PLAIN, TILES])),
            color(0.5, 0.95),
            color(0.3, 0.7),
            float(rng.uniform(0.3, 1.0)),
        ),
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
    for a, b in (
        ((wx0, wz0), (wx1, wz0)),
        ((wx1, wz0), (wx1, wz1)),
        ((wx1, wz1), (wx0, wz1)),
        ((wx0, wz1), (wx0, wz0)),
    ):
        add(
            _quad(
                np.array(
                    [[a[0], 0, a[1]], [b[0], 0, b[1]], [b[0], height, b[1]], [a[0], height, a[1]]]
                )
            ),
            1,
        )

    n = int(rng.integers(2, 7)) if n_furniture is None else n_furniture
    for _ in range(n):
        side = int(rng.integers(4))
        depth = rng.uniform(0.3, min(0.9, margin[side] - 0.3))
        length = rng.uniform(0.5, 1.8)
        tall = rng.uniform(0.4, 2.0)
        if side in (0, 2):  # along the x = const walls
            xa = wx0 if side == 0 else wx1 - depth
            zc = rng.uniform(wz0 + length / 2, wz1 - length / 2)
            lo, hi = (
                np.array([xa, 0, zc - length / 2]),
                np.array([xa + depth, tall, zc + length / 2]),
            )
        else:
            za = wz0 if side == 1 else wz1 - depth
            xc = rng.uniform(wx0 + length / 2, wx1 - length / 2)
            lo, hi = (
                np.array([xc - length / 2, 0, za]),
                np.array([xc + length / 2, tall, za + depth]),
            )
        materials.append(
            Material(
                int(rng.choice([PLAIN, PLAIN, CHECKER, WOOD])),
                color(),
                color(),
                float(rng.uniform(0.1, 0.4)),
            )
        )
        add(_box(lo, hi), len(materials) - 1)

    # concatenate() is annotated as returning a Geometry; given only Trimesh parts it returns a
    # Trimesh.
    mesh = cast(trimesh.Trimesh, trimesh.util.concatenate(parts))
    light = np.array([rng.uniform(x0, x1), height - 0.05, rng.uniform(z0, z1)])
    return Room(
        mesh=mesh,
        face_material=np.asarray(mats, dtype=np.int64),
        materials=tuple(materials),
        light=light,
    )
