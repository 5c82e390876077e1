"""Per-camera, per-joint visibility by ray test (the FRAME layout's ``masks``).

Joints lie *inside* the body mesh (inside limbs and the torso), so "is the joint the first thing
the ray sees" would call every joint occluded by its own skin. The rule:

1. **in view**: the camera model projects the joint validly (inside its field of view), the pixel
   lies inside the image rectangle, and the ray is within the lens's ``max_angle`` of the optical
   axis (the rendered image circle);
2. **occluded**: a ray from the camera centre toward the joint meets, before
   ``distance(joint) - radius(joint)``, a surface that is not one of the joint's *own* body links
   (``own_links[j]``: typically the link the joint belongs to and its parent/child links, whose
   skin wraps the joint). Room surfaces (furniture, walls) always occlude. ``radius`` is the local
   limb radius: the ray enters the joint's own limb about that far in front of the joint;
3. **visible** = in view and not occluded.

A good ``radius`` is the joint's depth inside the body (minus its signed distance to the body's
shapes, e.g. ``Body.signed_distance``) plus ~1 cm: torso joints sit ~10 cm deep, limb joints a
few cm, and a neighbouring link's skin (the neck around the top of the spine) lies within it.

So a forearm pointing at the camera does not hide its own elbow (the forearm is one of the
elbow's own links), while the other hand in front of the elbow does. Without link information
(``face_link`` None) every body surface before ``distance - radius`` occludes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from egogeom._checks import as_tensor, check_trailing
from egogeom.cameras.base import CameraModel
from egogeom.synth.raycast import BODY, RayScene
from egogeom.synth.shapes import PosedShapes, segments_blocked

__all__ = [
    "JointVisibility",
    "joint_visibility",
    "own_link_matrix",
    "own_links_from_tree",
    "shapes_visibility",
]


class JointVisibility(NamedTuple):
    """Per-joint results for one camera (``J`` joints).

    uv: ``(J, 2)`` projected pixels; points_cam: ``(J, 3)`` joints in the camera frame;
    in_view, occluded, visible: ``(J,)`` bool.
    """

    uv: Tensor
    points_cam: Tensor
    in_view: Tensor
    occluded: Tensor
    visible: Tensor


def own_link_matrix(joint_links: Sequence[Sequence[int]], n_links: int) -> np.ndarray:
    """``(J, n_links)`` bool matrix from per-joint lists of own link ids."""
    own = np.zeros((len(joint_links), n_links), dtype=bool)
    for j, links in enumerate(joint_links):
        for link in links:
            if not 0 <= int(link) < n_links:
                raise ValueError(f"joint_links[{j}]: link id {link} outside [0, {n_links})")
            own[j, int(link)] = True
    return own


def own_links_from_tree(joint_link: Sequence[int], link_parent: Sequence[int]) -> np.ndarray:
    """``(J, L)`` own links: each joint's link and that link's parent (``link_parent[l]``, -1 for
    the root). A joint at a link's origin (elbow, knee) sits where the parent's limb (upper arm)
    meets the link's (forearm): both wrap it."""
    n = len(link_parent)
    lists = []
    for link in joint_link:
        parent = int(link_parent[int(link)])
        lists.append([int(link)] + ([parent] if parent >= 0 else []))
    return own_link_matrix(lists, n)


def joint_visibility(
    joints_world: Tensor,
    T_world_cam: Tensor,
    camera: CameraModel,
    scene: RayScene,
    face_link: np.ndarray | None = None,
    own_links: np.ndarray | None = None,
    joint_radius: Tensor | np.ndarray | float = 0.05,
    max_angle: float = math.pi,
    body_geom: int = BODY,
) -> JointVisibility:
    """Visibility of joints in one camera (see the module docstring for the rule).

    Args:
        joints_world: ``(J, 3)`` joint positions, world frame.
        T_world_cam: ``(4, 4)`` camera pose.
        camera: the (unbatched) camera model.
        scene: the frame's :class:`RayScene` (room and posed body).
        face_link: ``(F,)`` int link id of each body face (-1: none), or None.
        own_links: ``(J, L)`` bool: which links are joint j's own (see :func:`own_link_matrix`).
        joint_radius: ``(J,)`` or scalar local limb radius around each joint (m).
        max_angle: the lens's half field of view (radians).
        body_geom: geometry id of the body in ``scene``.
    """
    joints_world = as_tensor("joints_world", joints_world)
    check_trailing("joints_world", joints_world, (None, 3))
    T_world_cam = as_tensor("T_world_cam", T_world_cam, dtype=joints_world.dtype)
    if joints_world.ndim != 2 or T_world_cam.shape != (4, 4):
        raise ValueError(
            f"joint_visibility: expected joints_world (J, 3) and T_world_cam (4, 4), "
            f"got {tuple(joints_world.shape)} and {tuple(T_world_cam.shape)}"
        )
    J = joints_world.shape[0]
    if (face_link is None) != (own_links is None):
        raise ValueError("joint_visibility: give both face_link and own_links, or neither")
    if own_links is not None and (own_links.ndim != 2 or own_links.shape[0] != J):
        raise ValueError(f"own_links: expected shape ({J}, L), got {tuple(own_links.shape)}")

    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    points_cam = (joints_world - t) @ R
    uv, valid = camera.project(points_cam.to(camera.dtype))
    dist_t = points_cam.norm(dim=-1)
    cos_angle = points_cam[:, 2] / dist_t.clamp_min(1e-12)
    in_view = valid & camera.in_image(uv) & (cos_angle >= math.cos(max_angle) - 1e-12)

    # occlusion: every hit between the camera and (distance - radius)
    p = points_cam.detach().double().cpu().numpy()
    dist = np.linalg.norm(p, axis=-1)
    radius = np.broadcast_to(np.asarray(joint_radius, dtype=np.float64), (J,))
    dirs_world = (
        joints_world.detach().double().cpu().numpy() - t.detach().double().cpu().numpy()
    ) / np.maximum(dist, 1e-12)[:, None]
    origin = np.broadcast_to(t.detach().double().cpu().numpy(), (J, 3))
    ray, geom, face, _ = scene.all_hits(origin, dirs_world, max_dist=np.maximum(dist - radius, 0.0))
    blocking = np.ones(len(ray), dtype=bool)
    if face_link is not None and own_links is not None:
        on_body = geom == body_geom
        link = np.where(on_body, np.asarray(face_link)[np.where(on_body, face, 0)], -1)
        own = np.zeros(len(ray), dtype=bool)
        has = link >= 0
        own[has] = own_links[ray[has], link[has]]
        blocking = ~(on_body & own)
    occluded_np = np.zeros(J, dtype=bool)
    occluded_np[ray[blocking]] = True
    occluded = torch.as_tensor(occluded_np, device=in_view.device)
    return JointVisibility(
        uv=uv,
        points_cam=points_cam,
        in_view=in_view,
        occluded=occluded,
        visible=in_view & ~occluded,
    )


def shapes_visibility(
    joints_world: np.ndarray,
    cam_centres: np.ndarray,
    in_view: np.ndarray,
    posed: PosedShapes,
    room: RayScene | None,
    own_links: np.ndarray,
    joint_radius: np.ndarray,
) -> np.ndarray:
    """The rule of this module for a whole action at once, against analytic body solids.

    joints_world (T, J, 3) float64; cam_centres (T, 3) one camera's centres; in_view (T, J)
    bool (rule 1, e.g. from the stored projections); posed: the body posed for the T frames
    (:meth:`~egogeom.synth.shapes.BodyShapes.posed`); room: the static room's scene (always
    occludes) or None; own_links (J, L); joint_radius (J,). Returns visible (T, J) bool: in view
    and no foreign solid nor room surface on the segment from the camera to ``distance(joint) -
    radius(joint)``.
    """
    T, J = in_view.shape
    frame, joint = np.nonzero(in_view)
    if len(frame) == 0:
        return np.zeros((T, J), dtype=bool)
    origin = cam_centres[frame]
    d = joints_world[frame, joint] - origin
    dist = np.linalg.norm(d, axis=-1)
    d /= np.maximum(dist, 1e-12)[:, None]
    limit = np.maximum(dist - np.broadcast_to(joint_radius, (J,))[joint], 0.0)
    ignore = own_links[joint][:, posed.shapes.link]  # (N, P): the joint's own links' solids
    blocked = segments_blocked(posed, frame, origin, d, limit, ignore=ignore)
    if room is not None:
        todo = np.flatnonzero(~blocked & (limit > 0))
        if len(todo):
            blocked[todo] = room.occluded(origin[todo], d[todo], limit[todo])
    out = np.zeros((T, J), dtype=bool)
    out[frame, joint] = ~blocked
    return out
