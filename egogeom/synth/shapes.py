"""The body as analytic solids for ray casting: spheres, capsules and boxes rigid in their links.

The generator renders and ray-tests the humanoid's own primitives (collision shapes, fillers and
an actor's hair pieces) exactly, instead of a tessellated mesh rebuilt into a ray-tracing BVH
every frame: posing a frame is one rigid transform per primitive (~20), and a ray batch meets
them in a handful of vectorised numpy operations.

* :class:`BodyShapes` holds the primitives in their link frames; :meth:`BodyShapes.posed` puts
  them in the world for one frame's (or many frames') ``T_world_link``.
* :meth:`PosedShapes.intersect` is the nearest entry of each ray (distance, primitive, world
  normal, hit point in its link's frame); rays sharing one origin (a camera, a light) are culled
  against each primitive's bounding sphere with one matrix product.
* :func:`segments_blocked` answers "does a solid meet this segment" (shadow and visibility rays)
  with optional per-ray ignored primitives (a joint's own limbs).

Every solid is convex, and the :class:`~egogeom.synth.body.Body` mesh is inscribed in the same
shapes, so a segment that misses these solids misses the mesh too. Origins are assumed outside
every solid (the cameras keep a clearance from the body, the light hangs under the ceiling): an
entry at distance <= ``t_min`` does not count.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import numpy as np

from egogeom.synth.humanoid import LINK_NAMES
from egogeom.synth.urdf import Primitive

__all__ = [
    "SPHERE",
    "CAPSULE",
    "BOX",
    "BodyShapes",
    "PosedShapes",
    "RayTiles",
    "Hits",
    "segments_blocked",
]

SPHERE, CAPSULE, BOX = 0, 1, 2
_KINDS = {"sphere": SPHERE, "capsule": CAPSULE, "box": BOX}
_LINK_GROUP = {
    "root": 5,
    "chest": 0,
    "neck": 6,
    "right_shoulder": 1,
    "right_elbow": 1,
    "right_wrist": 1,
    "left_shoulder": 2,
    "left_elbow": 2,
    "left_wrist": 2,
    "right_hip": 3,
    "right_knee": 3,
    "right_ankle": 3,
    "left_hip": 4,
    "left_knee": 4,
    "left_ankle": 4,
}


@dataclasses.dataclass(frozen=True, eq=False)
class BodyShapes:
    """Primitives in their link frames (``P`` of them, numpy float64).

    ``link`` (P,) index into :data:`~egogeom.synth.humanoid.LINK_NAMES`; ``kind`` (P,) SPHERE,
    CAPSULE or BOX; ``centre`` (P, 3) and ``rotation`` (P, 3, 3) (columns: the primitive's axes;
    a capsule runs along its third) in the link frame; ``radius``, ``half_length`` (P,);
    ``half_extents`` (P, 3); ``names``; ``bound`` (P,) radius of a sphere about ``centre`` that
    holds the primitive.
    """

    link: np.ndarray
    kind: np.ndarray
    centre: np.ndarray
    rotation: np.ndarray
    radius: np.ndarray
    half_length: np.ndarray
    half_extents: np.ndarray
    names: tuple[str, ...]

    @classmethod
    def from_primitives(cls, prims: Sequence[Primitive]) -> BodyShapes:
        return cls(
            link=np.array([LINK_NAMES.index(p.link) for p in prims], dtype=np.int64),
            kind=np.array([_KINDS[p.kind] for p in prims], dtype=np.int64),
            centre=np.array([p.centre for p in prims], dtype=np.float64).reshape(-1, 3),
            rotation=np.array([p.rotation for p in prims], dtype=np.float64).reshape(-1, 3, 3),
            radius=np.array([p.radius for p in prims], dtype=np.float64),
            half_length=np.array([p.half_length for p in prims], dtype=np.float64),
            half_extents=np.array([p.half_extents for p in prims], dtype=np.float64).reshape(-1, 3),
            names=tuple(p.name for p in prims),
        )

    @property
    def n(self) -> int:
        return int(self.kind.shape[0])

    @property
    def bound(self) -> np.ndarray:
        return np.where(
            self.kind == BOX,
            np.linalg.norm(self.half_extents, axis=-1),
            self.radius + self.half_length,
        )

    @functools.cached_property
    def cull(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Culling spheres: a long capsule gets several along its axis, each holding its part
        (so each is at most 1.5 radii). Returns the owner primitive (S,), the offset along the
        primitive's third axis (S,), the sphere radius (S,) and the first sphere of each
        primitive (P,)."""
        owner: list[int] = []
        offset: list[float] = []
        radius: list[float] = []
        first: list[int] = []
        for p in range(self.n):
            first.append(len(owner))
            if self.kind[p] == BOX:  # (the feet: one sphere through the corners)
                long, half, k = 0.0, 0.0, 1
                r = float(np.linalg.norm(self.half_extents[p]))
            else:  # a piece of length 2 half of the axis, swept by the radius: half + radius
                long, rr = float(self.half_length[p]), float(self.radius[p])
                k = max(1, int(np.ceil(2.0 * long / max(rr, 1e-9))))
                half = long / k
                r = half + rr
            for i in range(k):
                owner.append(p)
                offset.append(-long + (2 * i + 1) * half)
                radius.append(r)
        return (
            np.asarray(owner, dtype=np.int64),
            np.asarray(offset),
            np.asarray(radius),
            np.asarray(first, dtype=np.int64),
        )

    @functools.cached_property
    def groups(self) -> tuple[np.ndarray, ...]:
        """Culling spheres by body part (chest, pelvis, head, each arm, each leg): index arrays into
        :attr:`cull`, each group tested first as one sphere around its members."""
        owner = self.cull[0]
        part = np.array([_LINK_GROUP[LINK_NAMES[int(self.link[o])]] for o in owner])
        return tuple(np.flatnonzero(part == g) for g in range(7) if (part == g).any())

    def posed(self, T_world_link: np.ndarray) -> PosedShapes:
        """The primitives in the world for ``T_world_link`` (..., L, 4, 4) (float64)."""
        T = np.asarray(T_world_link, dtype=np.float64)
        if T.shape[-3:] != (len(LINK_NAMES), 4, 4):
            raise ValueError(
                f"T_world_link: expected shape (..., {len(LINK_NAMES)}, 4, 4), got {T.shape}"
            )
        Tl = T[..., self.link, :, :]  # (..., P, 4, 4)
        R = Tl[..., :3, :3]
        centre = (R @ self.centre[..., None])[..., 0] + Tl[..., :3, 3]
        return PosedShapes(self, centre, R @ self.rotation, T)


@dataclasses.dataclass(frozen=True)
class Hits:
    """Nearest hits of ``N`` rays: ``t`` (N,) distance (inf: miss), ``prim`` (N,) primitive index
    (-1: miss), ``normal`` (N, 3) unit outward world normal (0 for a miss), ``link_point`` (N, 3)
    the hit point in its primitive's link frame (0 for a miss)."""

    t: np.ndarray
    prim: np.ndarray
    normal: np.ndarray
    link_point: np.ndarray


def _capsule_entry(
    ou: np.ndarray,
    oo: np.ndarray,
    od: np.ndarray,
    du: np.ndarray,
    radius: np.ndarray,
    half_length: np.ndarray,
) -> np.ndarray:
    """(M,) entry distance of unit rays into capsules (a sphere: half length 0), from the
    scalars ``ou = o.u``, ``oo = |o|^2``, ``od = o.d``, ``du = d.u`` (o: origin minus centre,
    u: the capsule's axis, d: the ray); inf where they miss."""
    r2 = radius * radius
    a = 1.0 - du * du
    b = od - ou * du
    c = oo - ou * ou - r2
    disc = b * b - a * c
    axial = a > 1e-12
    hit_cyl = axial & (disc >= 0.0)
    tc = (-b - np.sqrt(np.maximum(disc, 0.0))) / np.where(axial, a, 1.0)
    zc = ou + tc * du
    side = hit_cyl & (np.abs(zc) <= half_length)
    # the end caps: the sphere on the side where the ray meets the axis' extension
    sh = np.where(axial, np.sign(zc), np.sign(ou)) * half_length
    ed = od - sh * du
    disc2 = ed * ed - (oo - 2.0 * sh * ou + sh * sh - r2)
    cap = (disc2 >= 0.0) & (hit_cyl | (~axial & (c <= 0.0)))
    tcap = np.where(cap, -ed - np.sqrt(np.maximum(disc2, 0.0)), np.inf)
    return np.where(side, tc, tcap)


def _box_entry(o: np.ndarray, d: np.ndarray, half_extents: np.ndarray) -> np.ndarray:
    """(M,) entry distance of rays (box frames) into boxes about the origin; inf: miss."""
    dsafe = np.where(np.abs(d) < 1e-12, np.where(d < 0, -1e-12, 1e-12), d)
    t1, t2 = (-half_extents - o) / dsafe, (half_extents - o) / dsafe
    tn = np.minimum(t1, t2).max(axis=-1)
    tf = np.maximum(t1, t2).min(axis=-1)
    return np.where(tn <= tf, tn, np.inf)


def _pair_entries(
    shapes: BodyShapes,
    centre: np.ndarray,
    axes: np.ndarray,
    prim: np.ndarray,
    o: np.ndarray,
    d: np.ndarray,
    t_min: float,
) -> np.ndarray:
    """(M,) entry distances for pairs: rays from world origins ``o`` (M, 3) (or one (3,)) along
    ``d`` (M, 3) into primitives ``prim`` (M,) posed at ``centre`` (M, 3), ``axes`` (M, 3, 3)."""
    rel = o - centre
    u = axes[:, :, 2]
    ou = np.einsum("ij,ij->i", rel, u)
    oo = np.einsum("ij,ij->i", rel, rel)
    od = np.einsum("ij,ij->i", rel, d)
    du = np.einsum("ij,ij->i", d, u)
    box = np.flatnonzero(shapes.kind[prim] == BOX)
    ol = np.einsum("mk,mkj->mj", rel[box], axes[box])
    return _solid_entries(shapes, prim, ou, oo, od, du, box, ol, d, axes[box], t_min)


def _origin_entries(
    shapes: BodyShapes,
    centre: np.ndarray,
    axes: np.ndarray,
    prim: np.ndarray,
    origin: np.ndarray,
    d: np.ndarray,
    t_min: float,
) -> np.ndarray:
    """:func:`_pair_entries` for rays from one ``origin`` (3,) into one frame's primitives
    (``centre`` (P, 3), ``axes`` (P, 3, 3)): the terms of the origin alone once per primitive,
    gathered per pair (the same numbers, fewer passes over the pairs)."""
    rel = origin - centre
    u = axes[:, :, 2]
    ou = np.einsum("ij,ij->i", rel, u)
    oo = np.einsum("ij,ij->i", rel, rel)
    ol = np.einsum("mk,mkj->mj", rel, axes)
    box = np.flatnonzero(shapes.kind[prim] == BOX)
    od = np.einsum("ij,ij->i", rel[prim], d)
    du = np.einsum("ij,ij->i", d, u[prim])
    pb = prim[box]
    return _solid_entries(shapes, prim, ou[prim], oo[prim], od, du, box, ol[pb], d, axes[pb], t_min)


def _solid_entries(
    shapes: BodyShapes,
    prim: np.ndarray,
    ou: np.ndarray,
    oo: np.ndarray,
    od: np.ndarray,
    du: np.ndarray,
    box: np.ndarray,
    ol: np.ndarray,
    d: np.ndarray,
    A: np.ndarray,
    t_min: float,
) -> np.ndarray:
    """(M,) entry distances of pairs from the scalars of :func:`_capsule_entry` (M,), the box
    pairs ``box`` (B,) with their origins in the box frames ``ol`` (B, 3) and frames ``A``
    (B, 3, 3), rays ``d`` (M, 3)."""
    t = _capsule_entry(ou, oo, od, du, shapes.radius[prim], shapes.half_length[prim])
    if len(box):
        dl = np.einsum("mk,mkj->mj", d[box], A)
        t[box] = _box_entry(ol, dl, shapes.half_extents[prim[box]])
    return np.where(t > t_min, t, np.inf)


def _local_normal(
    kind: np.ndarray, q: np.ndarray, half_length: np.ndarray, half_extents: np.ndarray
) -> np.ndarray:
    """(M, 3) unit outward normals at local points ``q`` on their primitives' surfaces."""
    n = q.copy()
    cap = kind == CAPSULE
    n[cap, 2] -= np.clip(q[cap, 2], -half_length[cap], half_length[cap])
    box = np.flatnonzero(kind == BOX)
    if len(box):
        rel = np.abs(q[box]) / np.maximum(half_extents[box], 1e-12)
        ax = rel.argmax(axis=-1)
        nb = np.zeros((len(box), 3))
        nb[np.arange(len(box)), ax] = np.sign(q[box, ax])
        n[box] = nb
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


@dataclasses.dataclass(frozen=True, eq=False)
class RayTiles:
    """Rays grouped into tiles of similar direction (neighbouring pixels), for culling a whole
    tile against a sphere at once: ``order`` (N,) ray indices sorted by tile, ``start`` and
    ``count`` (n,) each tile's slice of ``order``, ``axis`` (n, 3) its unit mean direction and
    ``half`` (n,) the largest angle between it and the tile's rays (radians)."""

    order: np.ndarray
    start: np.ndarray
    count: np.ndarray
    axis: np.ndarray
    half: np.ndarray

    @classmethod
    def from_dirs(cls, dirs: np.ndarray, tile: np.ndarray) -> RayTiles:
        """Tiles of unit ``dirs`` (N, 3) by integer tile ids ``tile`` (N,)."""
        order = np.argsort(tile, kind="stable")
        _, start, count = np.unique(tile[order], return_index=True, return_counts=True)
        d = dirs[order]
        axis = np.add.reduceat(d, start, axis=0) if len(d) else np.zeros((0, 3))
        axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
        cos = np.einsum("ij,ij->i", d, np.repeat(axis, count, axis=0))
        half = np.maximum.reduceat(np.arccos(np.clip(cos, -1.0, 1.0)), start) if len(d) else cos
        return cls(order, start, count, axis, half + 1e-9)

    @classmethod
    def pixel_tiles(cls, dirs: np.ndarray, pixel: np.ndarray, width: int, size: int) -> RayTiles:
        """Tiles of ``size`` x ``size`` pixels (flat pixel indices ``pixel`` of an image of
        ``width`` columns)."""
        per_row = (width + size - 1) // size
        tile = (pixel // width // size) * per_row + (pixel % width) // size
        return cls.from_dirs(dirs, tile)

    def subset(self, keep: np.ndarray, dirs: np.ndarray) -> RayTiles:
        """The tiles of the rays ``keep`` (N,) bool selects, for new unit ``dirs`` (K, 3) of
        those rays (in ray order), without sorting again."""
        new_index = np.cumsum(keep) - 1  # position of each kept ray among the kept
        kept = keep[self.order]
        order = new_index[self.order[kept]]
        tile = np.repeat(np.arange(len(self.count)), self.count)[kept]
        first = np.r_[True, tile[1:] != tile[:-1]] if len(tile) else np.zeros(0, dtype=bool)
        start = np.flatnonzero(first)
        count = np.diff(np.r_[start, len(tile)])
        d = dirs[order]
        if len(d) == 0:
            return RayTiles(order, start, count, np.zeros((0, 3)), np.zeros(0))
        axis = np.add.reduceat(d, start, axis=0)
        axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
        cos = np.einsum("ij,ij->i", d, np.repeat(axis, count, axis=0))
        half = np.maximum.reduceat(np.arccos(np.clip(cos, -1.0, 1.0)), start)
        return RayTiles(order, start, count, axis, half + 1e-9)

    @staticmethod
    def concat(parts: Sequence[RayTiles]) -> RayTiles:
        """Tiles of several ray sets one after the other (ray indices offset accordingly)."""
        orders, starts, n_rays, n_order = [], [], 0, 0
        for t in parts:
            orders.append(t.order + n_rays)
            starts.append(t.start + n_order)
            n_rays += len(t.order)
            n_order += len(t.order)
        return RayTiles(
            np.concatenate(orders),
            np.concatenate(starts),
            np.concatenate([t.count for t in parts]),
            np.concatenate([t.axis for t in parts]),
            np.concatenate([t.half for t in parts]),
        )

    def rotated(self, R: np.ndarray) -> RayTiles:
        """The same tiles with their axes turned by ``R`` (3, 3) (camera to world)."""
        return dataclasses.replace(self, axis=self.axis @ R.T)


# Slack of the cone test's cosine threshold: far above the few ulp by which the angle-sum
# formula and one cosine of the summed angle differ, far below any angle that matters.
_CONE_SLACK = 1e-9


def _cone_test(cosang: np.ndarray, alpha: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(n, S) bool: the cone of half-angle ``half`` (n,) around a tile axis meets the sphere
    seen under half-angle ``alpha`` (S,), given ``cosang`` (n, S) of the angle between the
    axis and the sphere's direction: ``angle <= alpha + half``, i.e. ``cosang >=
    cos(alpha + half)``, from the angle-sum formula (outer products instead of a cosine per
    element; a little slack so it keeps every pair the exact test keeps)."""
    thr = np.multiply.outer(np.cos(half), np.cos(alpha))
    thr -= np.multiply.outer(np.sin(half), np.sin(alpha))
    thr -= _CONE_SLACK
    cand = cosang >= thr
    # alpha + half >= pi: the cone holds the whole sphere (the formula would wrap around)
    rows = np.flatnonzero(half + alpha.max(initial=0.0) >= np.pi - _CONE_SLACK)
    if len(rows):
        cand[rows] |= alpha[None] + half[rows, None] >= np.pi - _CONE_SLACK
    return cand


@dataclasses.dataclass(frozen=True, eq=False)
class PosedShapes:
    """:class:`BodyShapes` in the world: ``centre`` (..., P, 3), ``axes`` (..., P, 3, 3)
    (columns: the primitive's axes), ``T_world_link`` (..., L, 4, 4)."""

    shapes: BodyShapes
    centre: np.ndarray
    axes: np.ndarray
    T_world_link: np.ndarray

    def _cull_centres(self) -> np.ndarray:
        owner, offset, _, _ = self.shapes.cull
        return self.centre[..., owner, :] + self.axes[..., owner, :, :][..., 2] * offset[:, None]

    def _pairs(
        self, origin: np.ndarray, dirs: np.ndarray, t_max: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ray, primitive) pairs where a ray from the one ``origin`` (3,) meets a culling
        sphere of the primitive: each body part's bounding sphere first, then its members."""
        owner, _, radius, _ = self.shapes.cull
        w_all = self._cull_centres() - origin  # (S, 3)
        rays, prims = [], []
        for members in self.shapes.groups:
            w, r = w_all[members], radius[members]
            centre = w.mean(axis=0)
            big = float((np.linalg.norm(w - centre, axis=-1) + r).max())
            b = dirs @ centre
            near = (float(centre @ centre) - b * b <= big * big) & (b >= -big)
            if t_max is not None:
                near &= b - big <= t_max
            idx = np.flatnonzero(near)
            if len(idx) == 0:
                continue
            b = dirs[idx] @ w.T  # (n, s)
            cand = ((w * w).sum(-1) - b * b <= r * r) & (b >= -r)
            if t_max is not None:
                cand &= b - r <= t_max[idx, None]
            # one pair per (ray, primitive), whichever of its spheres the ray meets
            own = owner[members]
            starts = np.flatnonzero(np.r_[True, own[1:] != own[:-1]])
            if len(starts) < len(own):
                cand = np.logical_or.reduceat(cand, starts, axis=1)
            i, j = np.nonzero(cand)
            rays.append(idx[i])
            prims.append(own[starts][j])
        if not rays:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return np.concatenate(rays), np.concatenate(prims)

    def _tile_pairs(
        self, origin: np.ndarray, tiles: RayTiles, skip: np.ndarray | None, exact: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ray, primitive) pairs of every ray of each tile whose cone meets a culling sphere
        of the primitive (rays from the one ``origin``). ``exact``: the cone test with one
        cosine per (tile, sphere) (the reference; the default :func:`_cone_test` keeps a
        superset of its pairs, so the hits are the same)."""
        _, _, radius, first = self.shapes.cull
        w = self._cull_centres() - origin
        dist = np.linalg.norm(w, axis=-1)
        inside = dist <= radius
        alpha = np.where(
            inside, np.pi, np.arcsin(np.minimum(1.0, radius / np.maximum(dist, 1e-12)))
        )
        cosang = tiles.axis @ (w / np.maximum(dist, 1e-12)[:, None]).T  # (n, S)
        if exact:
            cand = cosang >= np.cos(np.minimum(alpha[None] + tiles.half[:, None], np.pi))
        else:
            cand = _cone_test(cosang, alpha, tiles.half)
        cand = np.logical_or.reduceat(cand, first, axis=1)  # (n, P)
        if skip is not None:
            cand &= ~skip[None]
        tile, prim = np.nonzero(cand)
        n = tiles.count[tile]
        total = int(n.sum())
        offsets = np.repeat(tiles.start[tile] - np.cumsum(n) + n, n) + np.arange(total)
        return tiles.order[offsets], np.repeat(prim, n)

    def _entries(
        self,
        origin: np.ndarray,
        dirs: np.ndarray,
        ray: np.ndarray,
        prim: np.ndarray,
        t_min: float,
        exact: bool = False,
    ) -> np.ndarray:
        if exact:
            return _pair_entries(
                self.shapes, self.centre[prim], self.axes[prim], prim, origin, dirs[ray], t_min
            )
        return _origin_entries(self.shapes, self.centre, self.axes, prim, origin, dirs[ray], t_min)

    def intersect(
        self,
        origin: np.ndarray,
        dirs: np.ndarray,
        t_max: np.ndarray | None = None,
        t_min: float = 0.0,
        tiles: RayTiles | None = None,
        skip: np.ndarray | None = None,
        exact: bool = False,
    ) -> Hits:
        """Nearest entry of the rays ``origin + t dirs`` (one origin (3,), unit dirs (N, 3))
        into the solids of one frame (``centre`` (P, 3)), with ``t_min < t < t_max``.

        ``tiles``: the rays' :class:`RayTiles` (in the world: cull tiles, not rays; faster for
        images); ``skip`` (P,) bool: primitives left out; ``exact``: see :meth:`_tile_pairs`.
        """
        if self.centre.ndim != 2:
            raise ValueError("intersect: pose one frame (centre (P, 3))")
        origin = np.asarray(origin, dtype=np.float64).reshape(3)
        dirs = np.asarray(dirs, dtype=np.float64)
        N = len(dirs)
        if tiles is not None:
            ray, prim = self._tile_pairs(origin, tiles, skip, exact)
        else:
            ray, prim = self._pairs(origin, dirs, t_max)
            if skip is not None:
                keep = ~skip[prim]
                ray, prim = ray[keep], prim[keep]
        t = np.full(N, np.inf)
        best = np.zeros(N, dtype=np.int64)
        if len(ray):
            tp = self._entries(origin, dirs, ray, prim, t_min, exact)
            np.minimum.at(t, ray, tp)
            win = np.flatnonzero(np.isfinite(tp) & (tp == t[ray]))
            best[ray[win]] = prim[win]  # (an exact tie keeps one of the tied primitives)
        if t_max is not None:
            t = np.where(t < t_max, t, np.inf)
        hit = np.isfinite(t)
        prim_hit = np.where(hit, best, -1)
        normal = np.zeros((N, 3))
        link_point = np.zeros((N, 3))
        idx = np.flatnonzero(hit)
        if len(idx):
            s = self.shapes
            p = best[idx]
            x = origin + t[idx, None] * dirs[idx]
            A = self.axes[p]
            q = np.einsum("mk,mkj->mj", x - self.centre[p], A)  # primitive frame
            n_l = _local_normal(s.kind[p], q, s.half_length[p], s.half_extents[p])
            normal[idx] = np.einsum("mjk,mk->mj", A, n_l)
            link_point[idx] = np.einsum("mjk,mk->mj", s.rotation[p], q) + s.centre[p]
        return Hits(t=t, prim=prim_hit, normal=normal, link_point=link_point)

    def blocked_from(
        self,
        origin: np.ndarray,
        dirs: np.ndarray,
        t_max: np.ndarray,
        t_min: float = 0.0,
        tiles: RayTiles | None = None,
        exact: bool = False,
    ) -> np.ndarray:
        """(N,) bool: a solid of this frame meets the segment ``origin + t dirs``,
        ``t_min < t < t_max`` (one origin (3,), e.g. the light: shadow rays toward it;
        ``tiles``: the rays grouped, ``exact``: see :meth:`intersect`)."""
        origin = np.asarray(origin, dtype=np.float64).reshape(3)
        dirs = np.asarray(dirs, dtype=np.float64)
        t_max = np.asarray(t_max, dtype=np.float64)
        if tiles is not None:
            ray, prim = self._tile_pairs(origin, tiles, None, exact)
        else:
            ray, prim = self._pairs(origin, dirs, t_max)
        out = np.zeros(len(dirs), dtype=bool)
        if len(ray):
            t = self._entries(origin, dirs, ray, prim, t_min, exact)
            out[ray[t < t_max[ray]]] = True
        return out


def segments_blocked(
    posed: PosedShapes,
    frame: np.ndarray,
    origins: np.ndarray,
    dirs: np.ndarray,
    t_max: np.ndarray,
    ignore: np.ndarray | None = None,
    t_min: float = 0.0,
) -> np.ndarray:
    """(N,) bool: a solid meets segment ``origins[i] + t dirs[i]``, ``t_min < t < t_max[i]``.

    ``posed``: shapes posed for many frames (``centre`` (T, P, 3)); ``frame`` (N,) the frame of
    each segment; ``ignore`` (N, P) bool: primitives that do not count for that segment.
    """
    if posed.centre.ndim != 3:
        raise ValueError("segments_blocked: pose the shapes for frames (centre (T, P, 3))")
    s = posed.shapes
    frame = np.asarray(frame, dtype=np.int64)
    origins = np.asarray(origins, dtype=np.float64)
    dirs = np.asarray(dirs, dtype=np.float64)
    t_max = np.asarray(t_max, dtype=np.float64)
    _, _, radius, first = s.cull
    w = posed._cull_centres()[frame] - origins[:, None]  # (N, S, 3)
    b = np.einsum("nsk,nk->ns", w, dirs)
    cand = (np.einsum("nsk,nsk->ns", w, w) - b * b <= radius * radius) & (b >= -radius)
    cand &= b - radius <= t_max[:, None]
    cand = np.logical_or.reduceat(cand, first, axis=1)
    if ignore is not None:
        cand &= ~ignore
    ray, prim = np.nonzero(cand)
    out = np.zeros(len(dirs), dtype=bool)
    if len(ray):
        f = frame[ray]
        t = _pair_entries(
            s, posed.centre[f, prim], posed.axes[f, prim], prim, origins[ray], dirs[ray], t_min
        )
        out[ray[t < t_max[ray]]] = True
    return out
