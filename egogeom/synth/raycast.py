"""Ray casting with embree (embreex, trimesh's engine), used directly: :class:`RayScene` holds
several triangle meshes in one BVH and answers nearest-hit, occlusion and all-hits queries."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import trimesh

__all__ = ["require_embree", "RayScene", "ROOM", "BODY"]

ROOM, BODY = 0, 1  # geometry ids in a frame's RayScene


def require_embree() -> Any:
    """The ``embreex`` modules (scene, mesh construction, device); a clear ImportError if missing.

    Without embree trimesh falls back to a pure-numpy ray test that takes seconds per image.
    """
    try:
        from embreex import mesh_construction, rtcore, rtcore_scene
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(
            "egogeom.synth rendering needs embree (trimesh's fast ray engine): pip install embreex "
            '(or pip install -e ".[synth]")'
        ) from err
    return rtcore_scene, mesh_construction, rtcore


_DEVICE: list[Any] = []


def _device() -> Any:
    """One embree device for the process: creating a device per scene costs ~10 ms."""
    if not _DEVICE:
        _DEVICE.append(require_embree()[2].EmbreeDevice())
    return _DEVICE[0]


def _f32(x: np.ndarray | float, shape: tuple[int, ...]) -> np.ndarray:
    """A writable, C-contiguous float32 array of ``shape`` (embree's input buffers)."""
    return np.require(
        np.broadcast_to(np.asarray(x, dtype=np.float32), shape), np.float32, ["C", "W"]
    )


class RayScene:
    """One embree scene holding several triangle meshes; geometry id = position in ``meshes``.

    This is the engine behind trimesh's ``RayMeshIntersector`` (embreex), used directly: one
    shared device, several meshes in one BVH (the room and the posed body: the nearest hit over
    both in one query), hit distances from embree, and occlusion-only queries for shadows.
    Building costs ~1.5 us per triangle (a 6k-face body: ~9 ms), so build once per frame and
    share the scene between the two views.
    """

    def __init__(self, meshes: Sequence[trimesh.Trimesh]) -> None:
        scene_mod, mesh_mod, _ = require_embree()
        self.meshes = tuple(meshes)
        self._scene = scene_mod.EmbreeScene(_device())
        self._normals = []
        self._empty = True
        for m in self.meshes:
            faces = np.asarray(m.faces, dtype=np.int32)
            if len(faces):
                mesh_mod.TriangleMesh(self._scene, np.asarray(m.vertices, dtype=np.float32), faces)
                self._empty = False
            else:  # keep geometry ids aligned with the mesh order: a far-away dummy triangle
                mesh_mod.TriangleMesh(self._scene, np.full((1, 3, 3), 1e9, dtype=np.float32))
            self._normals.append(np.asarray(m.face_normals, dtype=np.float64))

    def face_normals(self, geom: int) -> np.ndarray:
        """``(F, 3)`` unit face normals of mesh ``geom``."""
        return self._normals[geom]

    def first_hit(
        self, origins: np.ndarray, dirs: np.ndarray, max_dist: np.ndarray | float | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest hit of rays ``origins, dirs (N, 3)`` (unit dirs).

        Returns:
            geom ``(N,)`` mesh index (-1: miss), face ``(N,)`` face index in that mesh (-1: miss),
            dist ``(N,)`` float64 distance along the ray (inf: miss).
        """
        n = len(dirs)
        if n == 0 or self._empty:
            return np.full(n, -1, np.int64), np.full(n, -1, np.int64), np.full(n, np.inf)
        o, d = _f32(origins, dirs.shape), _f32(dirs, dirs.shape)
        kw = {} if max_dist is None else {"dists": _f32(max_dist, (n,))}
        out = self._scene.run(o, d, output=1, **kw)
        geom = out["geomID"].astype(np.int64)
        hit = geom >= 0
        face = np.where(hit, out["primID"], -1).astype(np.int64)
        dist = np.where(hit, out["tfar"].astype(np.float64), np.inf)
        return geom, face, dist

    def occluded(
        self, origins: np.ndarray, dirs: np.ndarray, max_dist: np.ndarray | float
    ) -> np.ndarray:
        """``(N,)`` bool: some surface lies on the ray before ``max_dist``."""
        n = len(dirs)
        if n == 0 or self._empty:
            return np.zeros(n, dtype=bool)
        o, d, t = _f32(origins, dirs.shape), _f32(dirs, dirs.shape), _f32(max_dist, (n,))
        return np.asarray(self._scene.run(o, d, dists=t, query="OCCLUDED")) != -1

    def all_hits(
        self,
        origins: np.ndarray,
        dirs: np.ndarray,
        max_dist: np.ndarray | float = np.inf,
        max_hits: int = 64,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every hit before ``max_dist`` along each ray (repeated nearest-hit queries).

        Returns flat arrays over the hits: ray index, geom, face, distance (each ``(M,)``).
        """
        n = len(dirs)
        origins = np.broadcast_to(origins, dirs.shape).astype(np.float64)
        limit = np.broadcast_to(np.asarray(max_dist, dtype=np.float64), (n,))
        start = np.zeros(n)
        live = np.arange(n)
        rays, geoms, faces, dists = [], [], [], []
        for _ in range(max_hits):
            if len(live) == 0:
                break
            o = origins[live] + dirs[live] * start[live, None]
            g, f, d = self.first_hit(o, dirs[live])
            d = d + start[live]
            ok = (g >= 0) & (d < limit[live])
            rays.append(live[ok])
            geoms.append(g[ok])
            faces.append(f[ok])
            dists.append(d[ok])
            live = live[ok]
            # step past the surface just hit (relative step: float32 inside embree)
            start[live] = d[ok] + np.maximum(1e-5, 1e-6 * d[ok])
        cat = lambda xs, dt: np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)  # noqa: E731
        return (
            cat(rays, np.int64),
            cat(geoms, np.int64),
            cat(faces, np.int64),
            cat(dists, np.float64),
        )
