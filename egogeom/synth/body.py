"""A triangle mesh of one actor's humanoid, posed per frame by moving each link rigidly.

The mesh is built once per actor from the humanoid's collision primitives (spheres, capsules,
boxes) plus the filler capsules of :func:`~egogeom.synth.humanoid.humanoid_model` (waist, belly,
pelvis, shoulders, neck). Each vertex belongs to exactly one link and is stored in that link's
frame, so posing a frame is one rigid transform per link: no re-triangulation, the faces and the
per-face link id / clothing colour never change. About 6k faces.

Tessellated spheres and capsules are inscribed in the analytic shapes, so
:meth:`Body.signed_distance` (exact, analytic, over the primitives) is positive for every point
outside the mesh as well: a head camera with positive distance is never inside the body mesh.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from egogeom._checks import as_tensor, check_trailing
from egogeom.synth.actor import PARTS, Actor
from egogeom.synth.extra import require
from egogeom.synth.humanoid import LINK_NAMES, HumanoidModel, humanoid_model
from egogeom.synth.urdf import Primitive

__all__ = ["Body", "LINK_PART", "primitive_signed_distance"]

#: Clothing part of each link's shapes (indices into the actor palette, see ``PARTS``).
LINK_PART: dict[str, str] = {
    "root": "bottom",
    "chest": "top",
    "neck": "skin",
    "right_hip": "bottom",
    "left_hip": "bottom",
    "right_knee": "shin",
    "left_knee": "shin",
    "right_ankle": "shoes",
    "left_ankle": "shoes",
    "right_shoulder": "sleeve",
    "left_shoulder": "sleeve",
    "right_elbow": "forearm",
    "left_elbow": "forearm",
    "right_wrist": "skin",
    "left_wrist": "skin",
}
_FILLER_PART = {
    "waist": "top",
    "belly": "top",
    "pelvis": "bottom",
    "clavicle": "top",
    "neck": "skin",
}


def _primitive_mesh(p: Primitive, detail: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (in the link frame) and faces of one primitive."""
    trimesh = require("trimesh")
    if p.kind == "sphere":
        sub = 2 if detail <= 1.0 else 3
        m = trimesh.creation.icosphere(subdivisions=sub, radius=p.radius)
    elif p.kind == "capsule":
        n = max(6, int(round(12 * detail)))
        m = trimesh.creation.capsule(height=2.0 * p.half_length, radius=p.radius, count=[n, n])
    else:
        m = trimesh.creation.box(extents=[2.0 * e for e in p.half_extents])
        if detail > 0.5:  # a few more triangles so the sole and toes shade smoothly
            m = m.subdivide().subdivide()
    R = np.asarray(p.rotation, dtype=np.float64)
    v = np.asarray(m.vertices, dtype=np.float64) @ R.T + np.asarray(p.centre)
    return v, np.asarray(m.faces, dtype=np.int64)


def _tensors(
    prims: tuple[Primitive, ...], dtype: torch.dtype, device: torch.device | str
) -> dict[str, Tensor]:
    kinds = {"sphere": 0, "capsule": 1, "box": 2}
    return {
        "link": torch.tensor([LINK_NAMES.index(p.link) for p in prims], device=device),
        "kind": torch.tensor([kinds[p.kind] for p in prims], device=device),
        "centre": torch.tensor([p.centre for p in prims], dtype=dtype, device=device),
        "rotation": torch.tensor([p.rotation for p in prims], dtype=dtype, device=device),
        "radius": torch.tensor([p.radius for p in prims], dtype=dtype, device=device),
        "half_length": torch.tensor([p.half_length for p in prims], dtype=dtype, device=device),
        "half_extents": torch.tensor([p.half_extents for p in prims], dtype=dtype, device=device),
    }


def _floored_norm(x: Tensor) -> Tensor:
    # sqrt with a floor: no NaN gradient at the centre of a shape
    return torch.sqrt((x * x).sum(-1).clamp_min(1e-24))


def primitive_signed_distance(
    points: Tensor, T_world_link: Tensor, prims: dict[str, Tensor]
) -> Tensor:
    """Exact signed distance to each primitive (negative inside).

    points: (..., N, 3) world; T_world_link: (..., L, 4, 4) -> (..., N, P).
    """
    T = T_world_link[..., prims["link"], :, :]  # (..., P, 4, 4)
    R = T[..., :3, :3] @ prims["rotation"]  # primitive axes in world, (..., P, 3, 3)
    c = (T[..., :3, :3] @ prims["centre"][..., None])[..., 0] + T[..., :3, 3]  # (..., P, 3)
    d = points[..., :, None, :] - c[..., None, :, :]  # (..., N, P, 3)
    local = (R[..., None, :, :, :].transpose(-1, -2) @ d[..., None])[..., 0]  # (..., N, P, 3)
    r = prims["radius"]
    sphere = _floored_norm(local) - r
    hl = prims["half_length"]
    axial = torch.clamp(local[..., 2], -hl, hl)
    seg = local - torch.stack([torch.zeros_like(axial), torch.zeros_like(axial), axial], dim=-1)
    capsule = _floored_norm(seg) - r
    q = local.abs() - prims["half_extents"]
    outside = _floored_norm(q.clamp_min(0.0)) * (q.max(dim=-1).values > 0)
    box = outside + q.max(dim=-1).values.clamp(max=0.0)
    kind = prims["kind"]
    return torch.where(kind == 0, sphere, torch.where(kind == 1, capsule, box))


class Body:
    """The posable mesh of one actor.

    Attributes (numpy, rest pose, every vertex in its own link's frame):
    ``vertices`` (V, 3), ``vertex_link`` (V,), ``faces`` (F, 3), ``face_link`` (F,) index into
    :data:`~egogeom.synth.humanoid.LINK_NAMES`, ``face_part`` (F,) index into ``PARTS``,
    ``face_colour`` (F, 3) RGB in [0, 1] from the actor's palette, ``face_primitive`` (F,) index
    into ``primitives`` (the shape a face was tessellated from). Vertices are grouped by link
    (``link_slices``), so posing is one matrix product per link.
    """

    def __init__(
        self, actor: Actor | None = None, *, detail: float = 1.0, fillers: bool = True
    ) -> None:
        self.actor = actor or Actor()
        self.model: HumanoidModel = humanoid_model(self.actor)
        prims = self.model.all_primitives if fillers else self.model.primitives
        self.primitives = prims
        per_link: dict[int, list[tuple[np.ndarray, np.ndarray, int, int]]] = {
            i: [] for i in range(len(LINK_NAMES))
        }
        for k, p in enumerate(prims):
            v, f = _primitive_mesh(p, detail)
            part = (
                _FILLER_PART.get(p.name, LINK_PART[p.link])
                if p.name != p.link
                else LINK_PART[p.link]
            )
            per_link[LINK_NAMES.index(p.link)].append((v, f, PARTS.index(part), k))
        verts, faces, vlink, flink, fpart, fprim = [], [], [], [], [], []
        self.link_slices: list[slice] = []
        n = 0
        for li in range(len(LINK_NAMES)):
            start = n
            for v, f, part_id, k in per_link[li]:
                fprim.append(np.full(len(f), k))
                verts.append(v)
                faces.append(f + n)
                vlink.append(np.full(len(v), li))
                flink.append(np.full(len(f), li))
                fpart.append(np.full(len(f), part_id))
                n += len(v)
            self.link_slices.append(slice(start, n))
        self.vertices = np.concatenate(verts)
        self.faces = np.concatenate(faces)
        self.vertex_link = np.concatenate(vlink)
        self.face_link = np.concatenate(flink)
        self.face_part = np.concatenate(fpart)
        self.face_primitive = np.concatenate(fprim)
        self._hair()
        palette = np.asarray(self.actor.palette, dtype=np.float64)
        self.face_colour = palette[self.face_part]
        self._prims_cache: dict[tuple[torch.dtype, torch.device], dict[str, Tensor]] = {}
        self._vertex_link_t = torch.from_numpy(self.vertex_link)

    def _hair(self) -> None:
        """Hair on the top and back of the head sphere (faces of the head whose centroid lies
        above the eyes' height and behind the face)."""
        head = [p for p in self.primitives if p.link == "neck" and p.kind == "sphere"][0]
        c = np.asarray(head.centre)
        on_head = self.face_link == LINK_NAMES.index("neck")
        cent = self.vertices[self.faces].mean(axis=1) - c
        r = head.radius
        hair = (
            on_head & (cent[:, 1] > 0.15 * r) & ~((cent[:, 0] > 0.45 * r) & (cent[:, 1] < 0.7 * r))
        )
        hair |= on_head & (cent[:, 0] < -0.3 * r) & (cent[:, 1] > -0.45 * r)
        # only faces of the head sphere itself, not the neck filler
        hair &= np.linalg.norm(cent, axis=1) > 0.8 * r
        self.face_part = np.where(hair, PARTS.index("hair"), self.face_part)

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def face_colour_u8(self) -> np.ndarray:
        """(F, 4) RGBA uint8 as trimesh stores face colours."""
        rgb = np.clip(np.round(self.face_colour * 255.0), 0, 255).astype(np.uint8)
        return np.concatenate([rgb, np.full((len(rgb), 1), 255, np.uint8)], axis=1)

    # -- posing ---------------------------------------------------------------------------------

    def posed_vertices(self, T_world_link: np.ndarray | Tensor) -> np.ndarray:
        """(V, 3) float64 world vertices for one frame's ``T_world_link`` (L, 4, 4)."""
        T = (
            T_world_link.detach().cpu().numpy()
            if isinstance(T_world_link, Tensor)
            else np.asarray(T_world_link)
        )
        if T.shape != (len(LINK_NAMES), 4, 4):
            raise ValueError(
                f"T_world_link: expected shape ({len(LINK_NAMES)}, 4, 4), got {T.shape}"
            )
        T = T.astype(np.float64, copy=False)
        out = np.empty_like(self.vertices)
        for li, sl in enumerate(self.link_slices):
            if sl.stop > sl.start:
                out[sl] = self.vertices[sl] @ T[li, :3, :3].T + T[li, :3, 3]
        return out

    def posed_vertices_batch(self, T_world_link: Tensor) -> Tensor:
        """(..., V, 3) world vertices for (..., L, 4, 4) link transforms (torch, any dtype)."""
        check_trailing("T_world_link", T_world_link, (len(LINK_NAMES), 4, 4))
        v = torch.as_tensor(self.vertices, dtype=T_world_link.dtype, device=T_world_link.device)
        T = T_world_link[..., self._vertex_link_t.to(T_world_link.device), :, :]  # (..., V, 4, 4)
        return (T[..., :3, :3] @ v[..., None])[..., 0] + T[..., :3, 3]

    def posed(self, T_world_link: np.ndarray | Tensor) -> Any:
        """A ``trimesh.Trimesh`` of the posed body with per-face colours (``process=False``, so
        face order and ``face_link`` stay valid)."""
        trimesh = require("trimesh")
        return trimesh.Trimesh(
            vertices=self.posed_vertices(T_world_link),
            faces=self.faces,
            face_colors=self.face_colour_u8(),
            process=False,
        )

    def rest_mesh(self) -> Any:
        """The mesh with every link at the identity (all shapes overlap at the origin)."""
        return self.posed(np.broadcast_to(np.eye(4), (len(LINK_NAMES), 4, 4)))

    # -- inside / outside ------------------------------------------------------------------------

    def _prim_tensors(self, dtype: torch.dtype, device: torch.device) -> dict[str, Tensor]:
        key = (dtype, device)
        if key not in self._prims_cache:
            self._prims_cache[key] = _tensors(self.primitives, dtype, device)
        return self._prims_cache[key]

    def signed_distance(self, points: Tensor, T_world_link: Tensor) -> Tensor:
        """Exact signed distance (metres, negative inside) of points to the posed body's shapes.

        points: (..., N, 3); T_world_link: (..., L, 4, 4) with matching leading dims -> (..., N).
        The mesh is inscribed in these shapes, so distance > 0 means outside the mesh too.
        """
        T_world_link = as_tensor("T_world_link", T_world_link)
        points = as_tensor("points", points, dtype=T_world_link.dtype, device=T_world_link.device)
        check_trailing("points", points, (None, 3))
        check_trailing("T_world_link", T_world_link, (len(LINK_NAMES), 4, 4))
        prims = self._prim_tensors(T_world_link.dtype, T_world_link.device)
        return primitive_signed_distance(points, T_world_link, prims).min(dim=-1).values

    def contains(self, points: Tensor, T_world_link: Tensor) -> Tensor:
        """(..., N) bool: inside (or on) any of the body's shapes."""
        return self.signed_distance(points, T_world_link) <= 0.0
