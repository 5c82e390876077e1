"""Everything rendering one actor needs, built once per process and actor (:class:`ActorKit`):
the body and its headset (from ``(seed, actor)``), its outfit, its solids as ray-cast, the
cameras' rays, and per joint the links that wrap it."""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import numpy as np
import torch

from egogeom.skeleton import FRAME69
from egogeom.synth.actor import sample_actor
from egogeom.synth.appearance import LookOptions, body_albedo, hair_pieces, sample_outfit
from egogeom.synth.body import Body, _tensors, primitive_signed_distance
from egogeom.synth.camera_rays import camera_rays
from egogeom.synth.humanoid import LINK_NAMES
from egogeom.synth.joints import FILLED_JOINTS, joint_table
from egogeom.synth.kinematics import HumanoidFK
from egogeom.synth.presets import Preset
from egogeom.synth.rig import default_rig
from egogeom.synth.seeds import Stream, stream_rng
from egogeom.synth.shapes import BodyShapes

__all__ = [
    "ActorKit",
    "actor_kit",
    "actor_rig",
    "actor_outfit",
    "look_options",
    "joint_links",
]


def actor_rig(preset: Preset, seed: int, actor: int) -> Any:
    """The actor's :class:`~egogeom.synth.rig.HeadsetRig`: the default rig at the preset's
    resolution and field of view, with this actor's mount and calibration jitter."""
    return _actor_parts(preset.resolution, preset.fov_deg, seed, actor)[1]


@functools.lru_cache(maxsize=16)
def _actor_parts(resolution: int, fov_deg: float, seed: int, actor: int) -> tuple[Any, Any]:
    rng = stream_rng(seed, Stream.ACTOR, actor)
    person = sample_actor(rng, actor)
    gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
    rig = default_rig(resolution, fov=math.radians(fov_deg)).jittered(gen)
    return person, rig


def look_options(preset: Preset) -> Any:
    """The preset's :class:`~egogeom.synth.appearance.LookOptions`."""
    return LookOptions(
        pattern_prob=preset.pattern_prob,
        sleeve=preset.sleeve,
        trouser=preset.trouser,
        skin_tone=preset.skin_tone,
        hair_styles=preset.hair_styles,
    )


def actor_outfit(preset: Preset, seed: int, actor: int) -> Any:
    """The actor's :class:`~egogeom.synth.appearance.Outfit` (its own stream, (seed, actor))."""
    return sample_outfit(stream_rng(seed, Stream.LOOK, actor), look_options(preset))


@dataclasses.dataclass(frozen=True, eq=False)
class ActorKit:
    """What rendering an actor needs, built once per process and actor.

    ``shapes``: the body's solids as rendered and ray-tested (collision shapes, fillers and the
    outfit's hair pieces, :class:`~egogeom.synth.shapes.BodyShapes`); ``outfit``: its
    :class:`~egogeom.synth.appearance.Outfit`; ``own_links``: (69, L) bool, the body links whose
    surface wraps each joint (they never hide it); ``joint_radius``: (69,) metres, how far in
    front of a joint its own limb's surface starts; ``filled``: (69,) bool, the joints the
    humanoid has (False: fingers). ``rigid`` (P,) bool: the solids of the head (``neck`` link),
    which move with the headset; ``head_hits`` (view -> :class:`~egogeom.synth.shapes.Hits`):
    each camera's rays met with them once, in the camera frame. ``body`` (the tessellated
    :class:`~egogeom.synth.body.Body` mesh) is built on first use only: the generator does not
    need it.
    """

    actor: Any
    rig: Any
    fk: Any
    shapes: Any
    outfit: Any
    rays: dict[str, Any]
    own_links: np.ndarray
    joint_radius: np.ndarray
    filled: np.ndarray
    rigid: np.ndarray
    head_hits: dict[str, Any]

    @functools.cached_property
    def body(self) -> Any:
        return Body(self.actor)

    @functools.cached_property
    def _prims(self) -> dict[str, torch.Tensor]:
        return _tensors(self.fk.model.all_primitives, torch.float64, torch.device("cpu"))

    def signed_distance(self, points: torch.Tensor, T_world_link: torch.Tensor) -> torch.Tensor:
        """Exact signed distance (m) of points (..., N, 3) to the body's shapes (as
        :meth:`~egogeom.synth.body.Body.signed_distance`, without building the mesh)."""
        T = T_world_link.to(torch.float64)
        return primitive_signed_distance(points.to(torch.float64), T, self._prims).min(-1).values

    def albedo(self, prim: np.ndarray, link_point: np.ndarray, footprint: np.ndarray) -> np.ndarray:
        """The outfit's colour at body hits (see :func:`~egogeom.synth.appearance.body_albedo`)."""
        return body_albedo(self.outfit, self.fk.model, self.shapes, prim, link_point, footprint)


# joints on the surface of their link (top of the head, toe tips): a small radius
_SURFACE_JOINTS = frozenset({"Head_end", "LeftToeBase_end", "RightToeBase_end"})


def joint_links(model: Any) -> tuple[list[int], list[int], np.ndarray]:
    """Per FRAME-69 joint its link index, each link's parent link (-1: root), and the radius.

    Radius: the limb radius of the joint's link (its largest sphere/capsule, or the foot box's
    half width), at most 6 cm; 1 cm for joints on the body's surface.
    """
    table = joint_table(model)
    parent = {j.child: j.parent for j in model.joints}
    link_parent = [
        LINK_NAMES.index(parent[n]) if parent.get(n) in LINK_NAMES else -1 for n in LINK_NAMES
    ]
    radius_of: dict[str, float] = {}
    for p in model.all_primitives:
        r = p.radius if p.kind != "box" else sorted(p.half_extents)[1]
        radius_of[p.link] = max(radius_of.get(p.link, 0.0), r)
    links, radii = [], []
    for name in FRAME69.names:
        link = (
            table[name][0]
            if name in table
            else ("left_wrist" if name.startswith("Left") else "right_wrist")
        )
        links.append(LINK_NAMES.index(link))
        radii.append(0.01 if name in _SURFACE_JOINTS else min(radius_of.get(link, 0.03), 0.06))
    return links, link_parent, np.asarray(radii)


@functools.lru_cache(maxsize=4)
def _actor_kit(preset: Preset, seed: int, actor: int) -> ActorKit:
    # trimesh and embree (visibility) load when a kit is built, not on import
    from egogeom.synth.visibility import own_links_from_tree

    person, rig = _actor_parts(preset.resolution, preset.fov_deg, seed, actor)
    fk = HumanoidFK(person, dtype=torch.float64)
    outfit = actor_outfit(preset, seed, actor)
    links, link_parent, radius = joint_links(fk.model)
    shapes = BodyShapes.from_primitives(fk.model.all_primitives + hair_pieces(fk.model, outfit))
    rays = {
        "left": camera_rays(rig.camera_left, rig.max_angle),
        "right": camera_rays(rig.camera_right, rig.max_angle),
    }
    filled = np.asarray([n in FILLED_JOINTS for n in FRAME69.names])
    neck = LINK_NAMES.index("neck")
    rigid = shapes.link == neck
    head_hits = {}
    for v in ("left", "right"):
        # the head in the camera frame: T_cam_neck = inv(T_neck_head @ T_head_cam)
        T_neck_head = np.eye(4)
        T_neck_head[:3, 3] = fk.model.head_centre
        T_head_cam = (rig.T_head_left if v == "left" else rig.T_head_right).double().numpy()
        T_cam_link = np.broadcast_to(np.eye(4), (len(LINK_NAMES), 4, 4)).copy()
        T_cam_link[neck] = np.linalg.inv(T_neck_head @ T_head_cam)
        head_hits[v] = shapes.posed(T_cam_link).intersect(np.zeros(3), rays[v].rays, skip=~rigid)
    return ActorKit(
        actor=person,
        rig=rig,
        fk=fk,
        shapes=shapes,
        outfit=outfit,
        rays=rays,
        own_links=own_links_from_tree(links, link_parent),
        joint_radius=radius,
        filled=filled,
        rigid=rigid,
        head_hits=head_hits,
    )


def actor_kit(preset: Preset, seed: int, actor: int) -> ActorKit:
    """The (cached) :class:`ActorKit` of ``actor``."""
    return _actor_kit(_kit_key(preset), seed, actor)


def _kit_key(preset: Preset) -> Preset:
    """The preset with the fields that do not change an actor's kit normalised (one cache
    entry per actor whatever the dataset's size)."""
    return dataclasses.replace(
        preset, name="", n_actors=1, sessions=1, actions=1, frames=(2, 2), clips=(1, 1)
    )
