"""Ray-cast fisheye rendering of a posed body in a room with embree (embreex, trimesh's engine).

Every pixel gets the ray that the egogeom camera model unprojects it to
(:func:`~egogeom.synth.camera_rays.camera_rays`), so a rendered image and the ``project``-ed 2D
joints agree exactly: a 3D point seen at pixel (u, v) is the point ``project`` maps to (u, v). Rays
are moved to the world by the camera pose ``T_world_cam`` and cast against one embree scene per
frame that holds the room (a few hundred triangles, ~0.1 ms to add) and the posed body (~6k
triangles, a few ms): embree returns the nearest hit over both and its distance in one query, and
both views of a frame share the scene.

Shading: albedo (the body's per-face colour, or the room's procedural texture at the hit point)
times ambient + Lambert from a point light, with a hard shadow ray toward the light (the body's
shadow on the floor). Pixels outside the image circle -- where the model's unprojection is invalid
or the ray is further than the lens's ``max_angle`` from the optical axis -- are black. Optional
vignetting and Gaussian sensor noise. Output: ``uint8 (H, W, 3)``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from torch import Tensor

from egogeom.synth.camera_rays import CameraRays
from egogeom.synth.raycast import BODY, ROOM, RayScene, require_embree
from egogeom.synth.scene import Room
from egogeom.synth.shapes import RayTiles

__all__ = [
    "RenderResult",
    "Renderer",
    "FrameScene",
    "Lighting",
    "ShapeRenderer",
    "save_jpeg",
]

# Shadow and secondary rays start this far (m) off the surface to not hit it again.
_SURFACE_EPS = 1e-4
# Share of the point light that reaches a shadowed point (soft, fake indirect light).
_SHADOW = 0.25


@dataclasses.dataclass(frozen=True, eq=False)
class RenderResult:
    """One rendered view.

    Attributes:
        image: ``(H, W, 3)`` uint8.
        depth: ``(H, W)`` float32 range (distance along the ray, m); inf where nothing was hit.
        body_face: ``(H, W)`` int64 index of the body face seen (-1: room, miss or outside).
        mask: ``(H, W)`` bool image circle.
    """

    image: np.ndarray
    depth: np.ndarray
    body_face: np.ndarray
    mask: np.ndarray


def _as_pose(name: str, T: Tensor | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    T = T.detach().cpu().numpy() if isinstance(T, Tensor) else np.asarray(T)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected shape (4, 4), got {tuple(T.shape)}")
    return T[:3, :3].astype(np.float64), T[:3, 3].astype(np.float64)


def face_colors_of(mesh: trimesh.Trimesh) -> np.ndarray:
    """``(F, 3)`` per-face colours in [0, 1] from a mesh's ``visual.face_colors``."""
    visual = mesh.visual
    if not isinstance(visual, trimesh.visual.ColorVisuals):
        raise ValueError(
            f"face_colors_of: the mesh has {type(visual).__name__} visuals, not colours; "
            "pass face_colors explicitly"
        )
    return np.asarray(visual.face_colors, dtype=np.float64)[:, :3] / 255.0


@dataclasses.dataclass(frozen=True, eq=False)
class FrameScene:
    """Everything one frame's views are cast against: the room (geometry ``ROOM``) and the posed
    body (geometry ``BODY``) in one embree scene, and the body's per-face colours ``(F, 3)``.

    ``normals``/``albedo`` are float32 lookup tables over all faces, room first, then body, then
    one row for "no hit" (zero normal, background colour); room albedo rows are computed per hit.
    """

    rays: RayScene
    body_colors: np.ndarray
    normals: np.ndarray
    albedo: np.ndarray
    n_room: int


class Renderer:
    """Renders bodies in one static room.

    Args:
        room: the static scene, or None for a body in empty space.
        ambient: share of light that is ambient (not from the point light, never shadowed).
        shadows: cast a shadow ray per lit pixel toward the light (the body's shadow on the floor).
        light: point light position (defaults to the room's, else 3 m above the origin).
        background: RGB in [0, 1] for rays that hit nothing.
    """

    def __init__(
        self,
        room: Room | None = None,
        ambient: float = 0.35,
        shadows: bool = True,
        light: np.ndarray | None = None,
        background: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        require_embree()
        self.room = room
        self._room_mesh = room.mesh if room is not None else trimesh.Trimesh()
        self.ambient = float(ambient)
        self.shadows = bool(shadows)
        if light is None:
            light = room.light if room is not None else np.array([0.0, 3.0, 0.0])
        self.light = np.asarray(light, dtype=np.float64)
        self.background = np.asarray(background, dtype=np.float64)

    def prepare(
        self, body: trimesh.Trimesh | None, face_colors: np.ndarray | None = None
    ) -> FrameScene:
        """Builds one frame's ray scene (do it once per frame, render both views from it).

        Args:
            body: the posed body mesh (world coordinates) or None.
            face_colors: ``(F, 3)`` RGB in [0, 1]; default: the mesh's ``visual.face_colors``.
        """
        body = body if body is not None else trimesh.Trimesh()
        if len(body.faces) == 0:
            colors = np.zeros((0, 3))
        else:
            colors = (
                face_colors_of(body)
                if face_colors is None
                else np.asarray(face_colors, dtype=np.float64)
            )
        if colors.shape != (len(body.faces), 3):
            raise ValueError(
                f"face_colors: expected shape ({len(body.faces)}, 3), got {colors.shape}"
            )
        rays = RayScene([self._room_mesh, body])
        n_room = len(self._room_mesh.faces)
        normals = np.concatenate(
            [rays.face_normals(ROOM), rays.face_normals(BODY), np.zeros((1, 3))]
        ).astype(np.float32)
        albedo = np.concatenate([np.zeros((n_room, 3)), colors, self.background[None]]).astype(
            np.float32
        )
        return FrameScene(
            rays=rays, body_colors=colors, normals=normals, albedo=albedo, n_room=n_room
        )

    def render(
        self,
        frame: FrameScene | trimesh.Trimesh | None,
        T_world_cam: Tensor | np.ndarray,
        rays: CameraRays,
        vignetting: float = 0.0,
        noise_std: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> RenderResult:
        """Renders one view.

        Args:
            frame: :meth:`prepare` output, or a posed body mesh (then prepared here), or None.
            T_world_cam: ``(4, 4)`` camera pose.
            rays: the camera's :func:`~egogeom.synth.camera_rays.camera_rays` (compute them once
                per camera).
            vignetting: brightness loss at the edge of the image circle (0 = none), quadratic in
                the ray angle.
            noise_std: Gaussian sensor noise in grey levels of 255 (needs ``rng``).
        """
        if not isinstance(frame, FrameScene):
            frame = self.prepare(frame)
        if noise_std > 0.0 and rng is None:
            raise ValueError("render: noise_std > 0 needs an rng (np.random.Generator)")
        R, t = _as_pose("T_world_cam", T_world_cam)
        dirs = (rays.rays @ R.T).astype(np.float32)
        geom, face, dist = frame.rays.first_hit(t, dirs)
        hit = geom >= 0
        on_body, on_room = geom == BODY, geom == ROOM
        # one global face id per pixel into the frame's lookup tables (last row: no hit)
        gid = np.where(hit, face + np.where(on_body, frame.n_room, 0), len(frame.normals) - 1)
        normal = frame.normals[gid]
        albedo = frame.albedo[gid]
        points = (t + dirs * np.where(hit, dist, 0.0).astype(np.float32)[:, None]).astype(
            np.float32
        )
        if on_room.any():
            assert self.room is not None
            # pixel footprint on the surface, larger at grazing incidence
            cos_in = np.abs(np.einsum("ij,ij->i", normal[on_room], dirs[on_room]))
            foot = dist[on_room] * rays.spacing[on_room] / np.maximum(cos_in, 0.2)
            albedo[on_room] = self.room.shade(
                points[on_room].astype(np.float64), face[on_room], foot
            )
        # two-sided surfaces: use the side that faces the camera
        normal *= np.where(np.einsum("ij,ij->i", normal, dirs) > 0, np.float32(-1), np.float32(1))[
            :, None
        ]

        to_light = self.light.astype(np.float32) - points
        light_dist = np.sqrt(np.einsum("ij,ij->i", to_light, to_light))
        to_light /= np.maximum(light_dist, 1e-9)[:, None]
        lambert = np.clip(np.einsum("ij,ij->i", normal, to_light), 0.0, 1.0)
        if self.shadows:
            idx = np.flatnonzero(hit & (lambert > 0))
            start = points[idx] + normal[idx] * np.float32(_SURFACE_EPS)
            blocked = frame.rays.occluded(start, to_light[idx], light_dist[idx] - 2 * _SURFACE_EPS)
            lambert[idx[blocked]] *= _SHADOW
        shade = np.where(hit, self.ambient + (1.0 - self.ambient) * lambert, 1.0).astype(np.float32)
        if vignetting > 0.0:
            top = max(float(rays.angle.max(initial=0.0)), 1e-9)
            shade *= (1.0 - vignetting * (rays.angle / top) ** 2).astype(np.float32)
        color = albedo * (shade * np.float32(255.0))[:, None]
        if noise_std > 0.0:
            assert rng is not None  # noise_std > 0 without an rng was refused above
            color += rng.normal(0.0, noise_std, color.shape).astype(np.float32)

        H, W = rays.height, rays.width
        image = np.zeros((H * W, 3), dtype=np.uint8)
        image[rays.index] = np.clip(np.rint(color), 0, 255).astype(np.uint8)
        depth = np.full(H * W, np.inf, dtype=np.float32)
        depth[rays.index] = dist
        body_face = np.full(H * W, -1, dtype=np.int64)
        body_face[rays.index] = np.where(on_body, face, -1)
        return RenderResult(
            image=image.reshape(H, W, 3),
            depth=depth.reshape(H, W),
            body_face=body_face.reshape(H, W),
            mask=rays.mask,
        )


def save_jpeg(path: str | Path, image: np.ndarray, quality: int = 90) -> None:
    """Writes ``image (H, W, 3) uint8`` as a JPEG (Pillow), atomically (temp file + rename)."""
    from PIL import Image

    path = Path(path)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[-1] != 3:
        raise ValueError(
            f"save_jpeg: expected a uint8 (H, W, 3) image, got {image.dtype} {image.shape}"
        )
    tmp = path.with_name(path.name + ".tmp")
    Image.fromarray(image).save(tmp, format="JPEG", quality=quality)
    tmp.replace(path)


# ------------------------------------------------------------------------------------------------
# The generator's renderer: analytic body solids (egogeom.synth.shapes) in a static room


@dataclasses.dataclass(frozen=True)
class Lighting:
    """One frame's light and camera response.

    ``position`` (3,) point light; ``colour`` (3,) its RGB strength (colour x intensity) at
    ``reference`` metres; ``falloff`` (m): the strength goes as ``1 / (1 + (d / falloff)^2)``
    normalised to 1 at ``reference`` (inf: no falloff); ``ambient`` (3,) RGB of the unshadowed
    ambient light; ``gain`` (3,) exposure x white balance applied to the sensor's RGB.
    """

    position: np.ndarray
    colour: np.ndarray = dataclasses.field(default_factory=lambda: np.full(3, 0.65))
    ambient: np.ndarray = dataclasses.field(default_factory=lambda: np.full(3, 0.35))
    gain: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))
    falloff: float = math.inf
    reference: float = 2.0


class ShapeRenderer:
    """Renders posed :class:`~egogeom.synth.shapes.PosedShapes` in one static room.

    The room's embree scene is built once (the room never moves); the body is met analytically
    per ray batch, so nothing is rebuilt per frame. Both views of a frame go through one room
    query, one material evaluation and one shadow query each. Shading: albedo x (ambient +
    light x Lambert x shadow x falloff), x the frame's gain, vignetting, Gaussian sensor noise;
    black outside the image circle. Shadows: a room point is shadowed where the segment to the
    light meets a body solid or a room surface (the body's shadow on the floor and furniture,
    furniture's shadows); a body point where it meets a room surface (no self-shadowing: the
    body is Lambert-shaded, which halves the shadow work).
    """

    def __init__(self, room: Room) -> None:
        require_embree()
        self.room = room
        self.scene = RayScene([room.mesh])
        self.room_normals = np.asarray(room.mesh.face_normals, dtype=np.float64)

    def render(
        self,
        body: Any,
        albedo: Any,
        views: Sequence[tuple[np.ndarray, CameraRays] | tuple[np.ndarray, CameraRays, Any]],
        lighting: Lighting,
        vignetting: float = 0.0,
        noise_std: float = 0.0,
        rng: np.random.Generator | None = None,
        rigid: np.ndarray | None = None,
        body_masks: list[np.ndarray] | None = None,
        reference: bool = False,
    ) -> list[np.ndarray]:
        """``(H, W, 3)`` uint8 images of the views.

        Args:
            body: the frame's :class:`~egogeom.synth.shapes.PosedShapes` (or None).
            albedo: ``f(prim (N,), link_point (N, 3), footprint (N,)) -> (N, 3)`` the body's
                colour at hits (e.g. :func:`~egogeom.synth.appearance.body_albedo`).
            views: ``(T_world_cam (4, 4), CameraRays[, Hits])`` per view. The optional
                :class:`~egogeom.synth.shapes.Hits` hold the view's rays' hits (camera frame)
                on the ``rigid`` primitives: solids that move with the camera (the head under
                a head-mounted camera), met once per actor instead of every frame.
            lighting: the frame's :class:`Lighting`.
            rigid: (P,) bool, the primitives of the precomputed hits (left out per frame).
            body_masks: a list to append each view's ``(H, W)`` bool body pixels to.
            reference: the previous, slower arithmetic (the equality tests' reference).
        """
        if noise_std > 0.0 and rng is None:
            raise ValueError("render: noise_std > 0 needs an rng (np.random.Generator)")
        sizes = [len(v[1].rays) for v in views]
        bounds = np.cumsum([0, *sizes])
        N = int(bounds[-1])
        poses = [_as_pose("T_world_cam", v[0]) for v in views]
        D = np.empty((N, 3))
        O = np.empty((N, 3))
        for k, (view, (R, t)) in enumerate(zip(views, poses, strict=True)):
            np.matmul(view[1].rays, R.T, out=D[bounds[k] : bounds[k + 1]])
            O[bounds[k] : bounds[k + 1]] = t
        geom, face, dist = self.scene.first_hit(O, D)
        on_body = np.zeros(N, dtype=bool)
        prim = np.full(N, -1, dtype=np.int64)
        normal = self.room_normals[np.where(geom >= 0, face, 0)]
        link_point = np.zeros((N, 3))
        if body is not None:
            for k, (view, (R, t)) in enumerate(zip(views, poses, strict=True)):
                lo, hi = int(bounds[k]), int(bounds[k + 1])
                fixed = view[2] if len(view) > 2 else None
                if fixed is not None:  # the rigid solids' hits, precomputed (camera frame)
                    idx = np.flatnonzero(fixed.t < dist[lo:hi])
                    j = lo + idx
                    dist[j] = fixed.t[idx]
                    normal[j] = fixed.normal[idx] @ R.T
                    prim[j] = fixed.prim[idx]
                    link_point[j] = fixed.link_point[idx]
                    on_body[j] = True
                hits = body.intersect(
                    t,
                    D[lo:hi],
                    t_max=dist[lo:hi],
                    tiles=view[1].tiles.rotated(R),
                    skip=rigid if fixed is not None else None,
                    exact=reference,
                )
                idx = np.flatnonzero(np.isfinite(hits.t))
                j = lo + idx
                on_body[j] = True
                dist[j] = hits.t[idx]
                normal[j] = hits.normal[idx]
                prim[j] = hits.prim[idx]
                link_point[j] = hits.link_point[idx]
        on_room = (geom >= 0) & ~on_body
        hit = on_room | on_body
        dist = np.where(hit, dist, 0.0)
        points = O + D * dist[:, None]
        # two-sided room surfaces: the side facing the camera
        facing = np.einsum("ij,ij->i", normal, D)
        normal[facing > 0] *= -1.0
        ang = np.concatenate([v[1].spacing for v in views])
        foot = dist * ang / np.maximum(np.abs(facing), 0.2)
        colour = np.zeros((N, 3), dtype=np.float32)
        room_idx = np.flatnonzero(on_room)
        body_idx = np.flatnonzero(on_body)
        if len(room_idx):
            colour[room_idx] = self.room.shade(points[room_idx], face[room_idx], foot[room_idx])
        if len(body_idx):
            colour[body_idx] = albedo(prim[body_idx], link_point[body_idx], foot[body_idx])

        to_light = lighting.position - points
        light_dist = np.sqrt(np.einsum("ij,ij->i", to_light, to_light))
        to_light /= np.maximum(light_dist, 1e-9)[:, None]
        lambert = np.einsum("ij,ij->i", normal, to_light)
        lit = hit & (lambert > 0)
        lit_idx = np.flatnonzero(lit)
        shade = np.zeros(N, dtype=np.float32)
        if len(lit_idx):
            start = normal[lit_idx]
            start *= _SURFACE_EPS
            start += points[lit_idx]
            shadow = self.scene.occluded(
                start,
                to_light[lit_idx],
                light_dist[lit_idx] - 2 * _SURFACE_EPS,
            )
            # the body's shadow on the room (the body itself gets Lambert shading only):
            # segments from the light (one origin) to the room points, culled in pixel tiles
            keep = np.zeros(N, dtype=bool)
            keep[lit_idx[~shadow]] = True
            keep &= on_room
            if body is not None and keep.any():
                sel = np.flatnonzero(keep)
                u = -to_light[sel]
                parts = []
                for k, view in enumerate(views):
                    lo, hi = int(bounds[k]), int(bounds[k + 1])
                    m = keep[lo:hi]
                    parts.append(view[1].tiles.subset(m, u[np.searchsorted(sel, lo) :][: m.sum()]))
                blocked = body.blocked_from(
                    lighting.position,
                    u,
                    light_dist[sel] - 1e-4,
                    tiles=RayTiles.concat(parts),
                    exact=reference,
                )
                shadow_full = np.zeros(N, dtype=bool)
                shadow_full[lit_idx[shadow]] = True
                shadow_full[sel[blocked]] = True
            else:
                shadow_full = np.zeros(N, dtype=bool)
                shadow_full[lit_idx[shadow]] = True
            lam = lambert[lit_idx]
            lam[shadow_full[lit_idx]] *= _SHADOW
            shade[lit_idx] = lam
        if math.isfinite(lighting.falloff):
            f0 = 1.0 + (lighting.reference / lighting.falloff) ** 2
            shade *= (f0 / (1.0 + (light_dist / lighting.falloff) ** 2)).astype(np.float32)
        amb = (lighting.ambient * 255.0 * lighting.gain).astype(np.float32)
        lc = (lighting.colour * 255.0 * lighting.gain).astype(np.float32)
        rgb = colour * (amb[None] + shade[:, None] * lc[None])
        images = []
        for k, view in enumerate(views):
            rays = view[1]
            c = rgb[bounds[k] : bounds[k + 1]]
            if vignetting > 0.0:
                c *= rays.vignette(vignetting)[:, None]
            if noise_std > 0.0:
                assert rng is not None
                c += np.float32(noise_std) * rng.standard_normal(c.shape, dtype=np.float32)
            image = np.zeros((rays.height * rays.width, 3), dtype=np.uint8)
            np.rint(c, out=c)
            image[rays.index] = np.clip(c, 0, 255, out=c)  # integral values: exact uint8 cast
            images.append(image.reshape(rays.height, rays.width, 3))
            if body_masks is not None:
                m = np.zeros(rays.height * rays.width, dtype=bool)
                m[rays.index] = on_body[bounds[k] : bounds[k + 1]]
                body_masks.append(m.reshape(rays.height, rays.width))
        return images
