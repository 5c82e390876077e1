"""The synthetic egocentric dataset: presets, the per-action pipeline and the dataset driver.

One **action** is made like this (every step a module of :mod:`egogeom.synth`):

1. motion (:func:`~egogeom.synth.motion.make_motion`): 1-3 DeepMimic clips, time-warped,
   mirrored, turned, moved, concatenated with blending, given head motion and grounded, for the
   sequence's actor (body size and proportions, :func:`~egogeom.synth.humanoid.sample_actor`);
2. kinematics (:class:`~egogeom.synth.humanoid.HumanoidFK`): link poses, the FRAME-69 joints and
   the head pose, then the headset (:class:`~egogeom.synth.rig.HeadsetRig`, per-actor mount and
   calibration jitter) gives the GT poses of M (``egocam_middle``), L and R;
3. per frame: the posed body mesh (:class:`~egogeom.synth.body.Body`) and the sequence's room
   (:func:`~egogeom.synth.scene.make_room`) in one embree scene, both fisheye views ray-cast
   from the egogeom cameras' own rays (:class:`~egogeom.synth.render.Renderer`), and each joint's
   visibility by ray test (:func:`~egogeom.synth.visibility.joint_visibility`);
4. the headset's own tracking (:func:`~egogeom.synth.tracking.track_poses`);
5. everything written in the FRAME layout by :class:`egogeom.io.ActionWriter` (atomically).

Stored arrays are float32; ``joints3D_cc`` and ``joints2D`` are computed in float64 *from the
rounded stored* joints and poses, so ``egogeom check`` recomputes them to ~1e-5 px. ``masks`` is
the ray-test visibility; the 40 finger joints (the humanoid has no fingers: they sit at the
wrist) are never marked visible.

**Determinism.** Every random stream is a :class:`numpy.random.SeedSequence` of
``(seed, tag, actor, session, action, ...)``: the actor (body, clothing, rig jitter) from
``(seed, actor)``, the room from ``(seed, actor, session)``, an action's motion, sensor noise
(per frame) and tracking from ``(seed, actor, session, action)``. Nothing depends on the global
RNGs, the worker that renders an action, or the order of the work; torch runs single-threaded
while generating so that its float reductions are reproducible. Same seed, same bytes.

**Resumable, parallel, sharded.** :func:`generate_dataset` writes ``synth.json`` (the
configuration; a folder made with another one is refused) and each touched sequence's ``meta``
(idempotently: an existing one must be identical), then every action of the plan whose folder does
not exist yet. Actions are published atomically, so a killed run leaves complete actions and one
staging folder per interrupted action, whose finished JPEG frames are reused. ``workers > 1``
renders actions in spawned processes (each builds its own embree scenes); ``shard=(k, n)`` takes
the actions whose global plan index ``i`` has ``i % n == k``, so shards run on several machines
and merge by copying folders.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
import multiprocessing as mp
import os
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egogeom.io import layout

__all__ = [
    "FPS",
    "Preset",
    "PRESETS",
    "get_preset",
    "ActionSpec",
    "plan_dataset",
    "select_shard",
    "sequence_name",
    "seed_sequence",
    "ActorKit",
    "actor_rig",
    "actor_kit",
    "action_motion",
    "motion_draw",
    "camera_clearance",
    "sequence_room",
    "action_arrays",
    "generate_action",
    "GenerationReport",
    "generate_dataset",
    "MANIFEST",
]

#: Frame rate of every synthetic action (frames per second), as the FRAME dataset's 30 fps videos.
FPS = 30.0
#: The configuration file written at the dataset root.
MANIFEST = "synth.json"
_FORMAT_VERSION = 2

# SeedSequence tags of the random streams
_PLAN, _ACTOR, _ROOM, _MOTION, _NOISE, _TRACK, _LOOK, _LIGHT = range(8)


@dataclasses.dataclass(frozen=True)
class Preset:
    """How large a synthetic dataset is and how it looks.

    ``n_actors`` x ``sessions`` sequences (``actorNN_seqK``, K from 1), ``actions`` actions per
    sequence, each of ``frames`` = (min, max) frames (drawn uniformly), concatenating ``clips`` =
    (min, max) DeepMimic clips; square images of ``resolution`` pixels; ``fov_deg`` the fisheyes'
    field of view; sensor ``noise_std`` (grey levels) and ``vignetting``; ``min_clearance`` (m):
    the least distance between a camera centre and the body a motion must keep (else it is drawn
    again).

    Looks (per actor, see :mod:`egogeom.synth.appearance`): ``pattern_prob`` share of garments
    with a pattern (stripes, checks, prints, dots; else plain); ``sleeve`` (min, max) share of
    the arm the top covers (0 sleeveless, 1 long); ``trouser`` (min, max) share of the leg the
    bottom covers (0.25 shorts, 1 full length); ``skin_tone`` (min, max) along the light (0) to
    very dark (1) ramp; ``hair_styles``: bald/short/medium/long/bun (False: all short).
    Light and camera (per action, smooth over its frames): ``light_jitter`` std of the light's
    log intensity; ``exposure_jitter`` std of the log exposure (per action, half of it drifting
    within the action); ``white_balance`` std of the log red and blue gains. Rooms (per
    sequence, :func:`~egogeom.synth.scene.make_room`): ``furniture`` (min, max) pieces.
    Motion (per action, :func:`~egogeom.synth.motion.make_motion`): ``splice_prob`` share of
    actions of upright clips whose spine, head and arms come from another upright clip;
    ``perturb_deg`` std of smooth per-joint angle changes; ``turn_deg`` std (degrees per
    second) of the heading's smooth change along the action (curved walks, turns).
    """

    name: str
    n_actors: int
    sessions: int
    actions: int
    frames: tuple[int, int]
    resolution: int
    clips: tuple[int, int] = (1, 3)
    fps: float = FPS
    fov_deg: float = 190.0
    jpeg_quality: int = 90
    noise_std: float = 2.0
    vignetting: float = 0.25
    min_clearance: float = 0.01
    pattern_prob: float = 0.75
    sleeve: tuple[float, float] = (0.0, 1.0)
    trouser: tuple[float, float] = (0.25, 1.0)
    skin_tone: tuple[float, float] = (0.0, 1.0)
    hair_styles: bool = True
    light_jitter: float = 0.15
    exposure_jitter: float = 0.2
    white_balance: float = 0.06
    furniture: tuple[int, int] = (3, 9)
    splice_prob: float = 0.6
    perturb_deg: float = 8.0
    turn_deg: float = 25.0

    def __post_init__(self) -> None:
        for name in ("n_actors", "sessions", "actions", "resolution"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"Preset.{name}: expected an integer >= 1, got {v!r}")
        for name in ("frames", "clips"):
            lo, hi = getattr(self, name)
            if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi):
                raise ValueError(
                    f"Preset.{name}: expected (min, max) integers, 1 <= min <= max, got {(lo, hi)}"
                )
        if self.frames[0] < 2:
            raise ValueError(f"Preset.frames: actions need at least 2 frames, got {self.frames}")
        if self.n_actors > 100:
            raise ValueError(
                f"Preset.n_actors: at most 100 (names actor00..actor99), got {self.n_actors}"
            )
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"Preset.jpeg_quality: expected 1..100, got {self.jpeg_quality}")
        for name in ("sleeve", "trouser", "skin_tone"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi <= 1.0:
                raise ValueError(
                    f"Preset.{name}: expected (min, max) with 0 <= min <= max <= 1, got {(lo, hi)}"
                )
        if not 0.0 <= self.perturb_deg <= 30.0:
            raise ValueError(f"Preset.perturb_deg: expected 0..30, got {self.perturb_deg!r}")
        if not 0.0 <= self.turn_deg <= 180.0:
            raise ValueError(f"Preset.turn_deg: expected 0..180, got {self.turn_deg!r}")
        for name in ("pattern_prob", "splice_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"Preset.{name}: expected 0..1, got {getattr(self, name)!r}")
        for name in ("light_jitter", "exposure_jitter", "white_balance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"Preset.{name}: expected a std in [0, 1], got {v!r}")
        lo, hi = self.furniture
        if not (isinstance(lo, int) and isinstance(hi, int) and 0 <= lo <= hi <= 20):
            raise ValueError(
                f"Preset.furniture: expected (min, max), 0 <= min <= max <= 20, got {(lo, hi)}"
            )

    @property
    def n_sequences(self) -> int:
        return self.n_actors * self.sessions

    @property
    def n_actions(self) -> int:
        return self.n_sequences * self.actions

    def to_dict(self) -> dict[str, Any]:
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }


#: ``tiny``: CI (360 frames, 64 px, seconds); ``small``: CPU experiments (14 actors x 2 sessions,
#: ~10k frames, 128 px); ``paper``: FRAME-like (256 px, 20 actors x 3 sessions, ~90k frames).
PRESETS: dict[str, Preset] = {
    "tiny": Preset(
        "tiny", n_actors=3, sessions=1, actions=2, frames=(60, 60), resolution=64, clips=(1, 2)
    ),
    "small": Preset("small", n_actors=14, sessions=2, actions=3, frames=(100, 140), resolution=128),
    "paper": Preset("paper", n_actors=20, sessions=3, actions=5, frames=(200, 400), resolution=256),
}


def get_preset(name: str | Preset, **overrides: Any) -> Preset:
    """A preset by name (see :data:`PRESETS`) with fields replaced by ``overrides`` (None: keep)."""
    if isinstance(name, Preset):
        base = name
    else:
        if name not in PRESETS:
            raise ValueError(f"preset: expected one of {', '.join(PRESETS)}, got {name!r}")
        base = PRESETS[name]
    changes = {k: v for k, v in overrides.items() if v is not None}
    for k in ("frames", "clips", "furniture", "sleeve", "trouser", "skin_tone"):
        if k in changes and isinstance(changes[k], (int, float)):
            changes[k] = (changes[k], changes[k])
        elif k in changes:
            changes[k] = tuple(changes[k])
    return dataclasses.replace(base, **changes) if changes else base


def seed_sequence(seed: int, *key: int) -> np.random.SeedSequence:
    """The random stream of ``key`` (tag, actor, session, action, ...) under dataset ``seed``."""
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    return np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key))


def _rng(seed: int, *key: int) -> np.random.Generator:
    return np.random.default_rng(seed_sequence(seed, *key))


def sequence_name(actor: int, session: int) -> str:
    """``actor03_seq2`` (``session`` counts from 1)."""
    return f"actor{actor:02d}_seq{session}"


# ---------------------------------------------------------------------------------------- plan
@dataclasses.dataclass(frozen=True)
class ActionSpec:
    """One action of the plan: ``index`` is its global position (the shard key)."""

    index: int
    actor: int
    session: int
    slot: int
    sequence: str
    name: str
    clips: tuple[str, ...]
    n_frames: int
    upper: str | None = None


def plan_dataset(preset: Preset, seed: int) -> list[ActionSpec]:
    """Every action of the dataset, in a fixed order (actor, session, slot).

    Each action's first clip walks through shuffled rounds of the 15 clips (so every clip is used
    about equally often); further clips (``preset.clips``) and the length (``preset.frames``) are
    drawn at random. An action of upright clips gets, with ``preset.splice_prob``, the upper
    body of another upright clip (``upper``). Folder names: ``<slot>_<clip>-<clip>[+<upper>]``.
    Depends on ``seed``, the preset's size fields and ``splice_prob`` only (not on the
    resolution or the shard).
    """
    from egogeom.synth.motion import CLIP_NAMES, UPRIGHT_CLIPS

    rng = _rng(seed, _PLAN)
    order: list[str] = []
    specs = []
    i = 0
    for a in range(preset.n_actors):
        for s in range(1, preset.sessions + 1):
            for slot in range(preset.actions):
                if not order:
                    order = [CLIP_NAMES[k] for k in rng.permutation(len(CLIP_NAMES))]
                clips = [order.pop()]
                n_clips = int(rng.integers(preset.clips[0], preset.clips[1] + 1))
                clips += [
                    CLIP_NAMES[int(k)] for k in rng.integers(len(CLIP_NAMES), size=n_clips - 1)
                ]
                n = int(rng.integers(preset.frames[0], preset.frames[1] + 1))
                upper = None
                if preset.splice_prob > 0 and all(c in UPRIGHT_CLIPS for c in clips):
                    donors = [c for c in UPRIGHT_CLIPS if c != clips[0]]
                    pick = int(rng.integers(len(donors)))
                    if rng.random() < preset.splice_prob:
                        upper = donors[pick]
                name = f"{slot:02d}_{'-'.join(clips)}" + (f"+{upper}" if upper else "")
                specs.append(
                    ActionSpec(
                        index=i,
                        actor=a,
                        session=s,
                        slot=slot,
                        sequence=sequence_name(a, s),
                        name=name,
                        clips=tuple(clips),
                        n_frames=n,
                        upper=upper,
                    )
                )
                i += 1
    return specs


def parse_shard(text: str) -> tuple[int, int]:
    """``"K/N"`` -> ``(K, N)`` with ``0 <= K < N``."""
    try:
        k_s, n_s = text.split("/")
        k, n = int(k_s), int(n_s)
    except ValueError as err:
        raise ValueError(f"shard: expected K/N (e.g. 0/4), got {text!r}") from err
    if not (n >= 1 and 0 <= k < n):
        raise ValueError(f"shard: expected 0 <= K < N, got {text!r}")
    return k, n


def select_shard(plan: Sequence[ActionSpec], shard: tuple[int, int] = (0, 1)) -> list[ActionSpec]:
    """The actions of shard ``(k, n)``: those whose ``index % n == k``."""
    k, n = shard
    if not (n >= 1 and 0 <= k < n):
        raise ValueError(f"shard: expected (k, n) with 0 <= k < n, got {shard}")
    return [s for s in plan if s.index % n == k]


# ---------------------------------------------------------------------------------------- actors
def actor_rig(preset: Preset, seed: int, actor: int) -> Any:
    """The actor's :class:`~egogeom.synth.rig.HeadsetRig`: the default rig at the preset's
    resolution and field of view, with this actor's mount and calibration jitter."""
    return _actor_parts(preset.resolution, preset.fov_deg, seed, actor)[1]


@functools.lru_cache(maxsize=16)
def _actor_parts(resolution: int, fov_deg: float, seed: int, actor: int) -> tuple[Any, Any]:
    from egogeom.synth.humanoid import sample_actor
    from egogeom.synth.rig import default_rig

    rng = _rng(seed, _ACTOR, actor)
    person = sample_actor(rng, actor)
    gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
    rig = default_rig(resolution, fov=math.radians(fov_deg)).jittered(gen)
    return person, rig


def look_options(preset: Preset) -> Any:
    """The preset's :class:`~egogeom.synth.appearance.LookOptions`."""
    from egogeom.synth.appearance import LookOptions

    return LookOptions(
        pattern_prob=preset.pattern_prob,
        sleeve=preset.sleeve,
        trouser=preset.trouser,
        skin_tone=preset.skin_tone,
        hair_styles=preset.hair_styles,
    )


def actor_outfit(preset: Preset, seed: int, actor: int) -> Any:
    """The actor's :class:`~egogeom.synth.appearance.Outfit` (its own stream, (seed, actor))."""
    from egogeom.synth.appearance import sample_outfit

    return sample_outfit(_rng(seed, _LOOK, actor), look_options(preset))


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
        from egogeom.synth.body import Body

        return Body(self.actor)

    @functools.cached_property
    def _prims(self) -> dict[str, torch.Tensor]:
        from egogeom.synth.body import _tensors

        return _tensors(self.fk.model.all_primitives, torch.float64, torch.device("cpu"))

    def signed_distance(self, points: torch.Tensor, T_world_link: torch.Tensor) -> torch.Tensor:
        """Exact signed distance (m) of points (..., N, 3) to the body's shapes (as
        :meth:`~egogeom.synth.body.Body.signed_distance`, without building the mesh)."""
        from egogeom.synth.body import primitive_signed_distance

        T = T_world_link.to(torch.float64)
        return primitive_signed_distance(points.to(torch.float64), T, self._prims).min(-1).values

    def albedo(self, prim: np.ndarray, link_point: np.ndarray, footprint: np.ndarray) -> np.ndarray:
        """The outfit's colour at body hits (see :func:`~egogeom.synth.appearance.body_albedo`)."""
        from egogeom.synth.appearance import body_albedo

        return body_albedo(self.outfit, self.fk.model, self.shapes, prim, link_point, footprint)


# joints on the surface of their link (top of the head, toe tips): a small radius
_SURFACE_JOINTS = frozenset({"Head_end", "LeftToeBase_end", "RightToeBase_end"})


def joint_links(model: Any) -> tuple[list[int], list[int], np.ndarray]:
    """Per FRAME-69 joint its link index, each link's parent link (-1: root), and the radius.

    Radius: the limb radius of the joint's link (its largest sphere/capsule, or the foot box's
    half width), at most 6 cm; 1 cm for joints on the body's surface.
    """
    from egogeom.skeleton import FRAME69
    from egogeom.synth.humanoid import LINK_NAMES
    from egogeom.synth.joints import joint_table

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
    from egogeom.skeleton import FRAME69
    from egogeom.synth.appearance import hair_pieces
    from egogeom.synth.humanoid import LINK_NAMES, HumanoidFK
    from egogeom.synth.joints import FILLED_JOINTS
    from egogeom.synth.render import camera_rays
    from egogeom.synth.shapes import BodyShapes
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


# ---------------------------------------------------------------------------------------- motion
_MAX_ATTEMPTS = 16
_HEAD_MOTION_ATTEMPTS = 12  # the last draws keep the clip's own neck motion (no added head motion)


def camera_clearance(
    kit: ActorKit, T_world_link: torch.Tensor, poses: dict[str, torch.Tensor]
) -> torch.Tensor:
    """(T,) least signed distance (m) of the three camera centres (L, R, M) to the posed body."""
    centres = torch.stack(
        [poses[c][:, :3, 3] for c in ("left", "right", "middle")], dim=1
    )  # (T, 3, 3)
    return kit.signed_distance(centres, T_world_link).min(dim=-1).values


def _camera_points(kit: ActorKit) -> torch.Tensor:
    """(3, 3) centres of L, R and M in the head frame."""
    rig = kit.rig
    return torch.stack(
        [rig.T_head_left[:3, 3], rig.T_head_right[:3, 3], rig.T_head_device[:3, 3]]
    ).double()


def _motion(preset: Preset, seed: int, spec: ActionSpec, kit: ActorKit) -> tuple[Any, int, float]:
    """The first draw whose cameras stay ``min_clearance`` outside the body in every frame.

    With a head-mounted rig, strong head pitch/yaw can swing the headset into the shoulders
    (dance, crawl, kick clips): such draws are redrawn; the last draws add no head motion. If no
    draw keeps the clearance, the one with the largest clearance is used, provided the cameras
    stay outside the body; else a RuntimeError names the action.
    """
    from egogeom.synth.motion import make_motion

    seconds = (spec.n_frames - 1) / preset.fps
    best: tuple[Any, int, float] | None = None
    for attempt in range(_MAX_ATTEMPTS):
        rng = _rng(seed, _MOTION, spec.actor, spec.session, spec.slot, attempt)
        m = make_motion(
            rng,
            kit.actor,
            list(spec.clips),
            seconds,
            fps=preset.fps,
            fk=kit.fk,
            head_motion=attempt < _HEAD_MOTION_ATTEMPTS,
            dtype=torch.float64,
            camera_clearance=preset.min_clearance + 0.005,
            camera_points=_camera_points(kit),
            upper=spec.upper,
            perturb_deg=preset.perturb_deg,
            turn_deg=preset.turn_deg,
        )
        if m.n_frames != spec.n_frames:  # pragma: no cover - make_motion cuts to the length asked
            raise RuntimeError(
                f"{spec.sequence}/{spec.name}: {m.n_frames} motion frames, expected {spec.n_frames}"
            )
        T = kit.fk.link_transforms(m)
        poses = kit.rig.poses(kit.fk.head(m, T).T_world_head)
        clearance = float(camera_clearance(kit, T, poses).min())
        if clearance >= preset.min_clearance:
            return m, attempt, clearance
        if best is None or clearance > best[2]:
            best = (m, attempt, clearance)
    assert best is not None
    if best[2] > 0.0:
        return best
    raise RuntimeError(
        f"{spec.sequence}/{spec.name}: in all {_MAX_ATTEMPTS} motion draws a camera enters "
        f"the body (best clearance {best[2]:.3f} m)"
    )


@functools.lru_cache(maxsize=64)
def _motion_cached(preset: Preset, seed: int, spec: ActionSpec) -> tuple[Any, int, float]:
    return _motion(preset, seed, spec, actor_kit(preset, seed, spec.actor))


def motion_draw(preset: Preset, seed: int, spec: ActionSpec) -> tuple[int, float]:
    """Which draw :func:`action_motion` kept for ``spec`` and its camera clearance (m)."""
    _, attempt, clearance = _motion_cached(preset, seed, spec)
    return attempt, clearance


def action_motion(preset: Preset, seed: int, spec: ActionSpec) -> Any:
    """The action's :class:`~egogeom.synth.motion.Motion` (float64, ``spec.n_frames`` frames).

    Drawn from the action's stream; a draw in which a camera comes closer than
    ``preset.min_clearance`` to the body (the headset in a shoulder) is replaced by the next
    (see :func:`motion_draw`).
    """
    return _motion_cached(preset, seed, spec)[0]


@functools.lru_cache(maxsize=8)
def _room(preset: Preset, seed: int, specs: tuple[ActionSpec, ...]) -> Any:
    from egogeom.synth.scene import make_room

    lo = np.full(2, np.inf)
    hi = np.full(2, -np.inf)
    for spec in specs:
        kit = actor_kit(preset, seed, spec.actor)
        joints, _ = kit.fk.joints(action_motion(preset, seed, spec))
        xz = joints[..., [0, 2]].reshape(-1, 2).numpy()
        lo, hi = np.minimum(lo, xz.min(0)), np.maximum(hi, xz.max(0))
    # 40 cm around everything the bodies reach, rounded outward to 1 cm (robust to float noise)
    lo = np.floor((lo - 0.4) * 100.0) / 100.0
    hi = np.ceil((hi + 0.4) * 100.0) / 100.0
    s = specs[0]
    room_seed = int(_rng(seed, _ROOM, s.actor, s.session).integers(2**62))
    area = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    return make_room(room_seed, area, n_furniture=preset.furniture)


def sequence_room(preset: Preset, seed: int, specs: Sequence[ActionSpec]) -> Any:
    """The sequence's :class:`~egogeom.synth.scene.Room`, built around all its actions' motions.

    ``specs``: every action of the sequence (from :func:`plan_dataset`), so that the room is the
    same whichever of them is rendered, by whichever process.
    """
    specs = tuple(sorted(specs, key=lambda s: s.index))
    if len({(s.actor, s.session) for s in specs}) != 1:
        raise ValueError("sequence_room: specs must all belong to one sequence")
    return _room(preset, seed, specs)


# ---------------------------------------------------------------------------------------- arrays
def _project(camera: Any, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of camera-frame points (-1 where the model cannot project them) and whether the
    model projects them validly."""
    uv_t, valid = camera.project(torch.from_numpy(points_cam))
    uv = uv_t.numpy()
    ok = valid.numpy() & np.isfinite(uv).all(-1)
    return np.where(np.isfinite(uv), uv, -1.0), ok


def action_arrays(
    preset: Preset, seed: int, spec: ActionSpec, motion: Any, kit: ActorKit
) -> dict[str, Any]:
    """Everything of an action except visibility, as stored (float32) plus float64 work copies.

    Returns a dict with ``joints_3d`` (T, 69, 3), ``poses`` / ``on_device_poses`` (cam -> (T, 4,
    4)), ``joints_cam`` / ``joints_2d`` (view -> (T, 69, 3) / (T, 69, 2)), all float32,
    ``in_view`` (view -> (T, 69) bool: validly projected into the image, within the lens's
    ``max_angle``) and ``T_world_link`` (T, L, 4, 4) float64 for posing the body.
    """
    from egogeom.synth.tracking import track_poses

    fk, rig = kit.fk, kit.rig
    T_link = fk.link_transforms(motion)
    joints, _ = fk.joints(motion, T_link)
    gt = rig.poses(fk.head(motion, T_link).T_world_head)
    tracked_mid = track_poses(
        gt["middle"], preset.fps, _rng(seed, _TRACK, spec.actor, spec.session, spec.slot)
    )
    extr = {"left": rig.T_device_left, "right": rig.T_device_right}
    poses = {"egocam_middle": gt["middle"], **{f"egocam_{v}": gt["middle"] @ extr[v] for v in extr}}
    on_device = {
        "egocam_middle": tracked_mid,
        **{f"egocam_{v}": tracked_mid @ extr[v] for v in extr},
    }
    f32 = lambda t: t.detach().to(torch.float32).cpu().numpy()  # noqa: E731
    out: dict[str, Any] = {
        "joints_3d": f32(joints),
        "poses": {k: f32(v) for k, v in poses.items()},
        "on_device_poses": {k: f32(v) for k, v in on_device.items()},
        "joints_cam": {},
        "joints_2d": {},
        "T_world_link": T_link,
    }
    j64 = out["joints_3d"].astype(np.float64)
    out["in_view"] = {}
    for v, cam in (("egocam_left", rig.camera_left), ("egocam_right", rig.camera_right)):
        T = out["poses"][v].astype(np.float64)
        pc = np.einsum("nji,nkj->nki", T[:, :3, :3], j64 - T[:, None, :3, 3])  # R^T (p - t)
        out["joints_cam"][v] = pc.astype(np.float32)
        uv, valid = _project(cam, pc)
        out["joints_2d"][v] = uv.astype(np.float32)
        # in view: validly projected, inside the image, within the lens's field of view
        inside = cam.in_image(torch.from_numpy(uv)).numpy()
        cos = pc[..., 2] / np.maximum(np.linalg.norm(pc, axis=-1), 1e-12)
        out["in_view"][v] = valid & inside & (cos >= math.cos(rig.max_angle) - 1e-12)
    return out


# ---------------------------------------------------------------------------------------- render
@functools.lru_cache(maxsize=4)
def _renderer(preset: Preset, seed: int, specs: tuple[ActionSpec, ...]) -> Any:
    from egogeom.synth.render import ShapeRenderer

    return ShapeRenderer(_room(preset, seed, specs))


def _sequence_specs(plan: Sequence[ActionSpec], spec: ActionSpec) -> tuple[ActionSpec, ...]:
    return tuple(s for s in plan if s.actor == spec.actor and s.session == spec.session)


def action_lighting(preset: Preset, seed: int, spec: ActionSpec, room: Any) -> list[Any]:
    """Per frame :class:`~egogeom.synth.render.Lighting` of an action: the room's light with a
    smooth drift of its intensity (``light_jitter``), the exposure (``exposure_jitter``: an
    offset per action plus a smooth drift) and the white balance (``white_balance``: red and
    blue gains per action plus a small drift). From the action's own stream: independent of the
    pose, the worker and the frame a resumed run starts at."""
    from egogeom.synth.motion import smooth_noise
    from egogeom.synth.render import Lighting

    rng = _rng(seed, _LIGHT, spec.actor, spec.session, spec.slot)
    n = spec.n_frames
    drift = smooth_noise(rng, n, preset.fps, 1.5, dims=4).numpy()  # (n, 4)
    exposure0 = rng.normal(0.0, preset.exposure_jitter)
    wb0 = rng.normal(0.0, preset.white_balance, size=2)
    out = []
    for t in range(n):
        log_i = preset.light_jitter * drift[t, 0]
        log_e = exposure0 + 0.5 * preset.exposure_jitter * drift[t, 1]
        wb = wb0 + 0.25 * preset.white_balance * drift[t, 2:4]
        gain = math.exp(log_e) * np.exp(np.array([wb[0], 0.0, wb[1]]))
        out.append(
            Lighting(
                position=room.light,
                colour=np.asarray(room.light_colour) * room.light_intensity * math.exp(log_i),
                ambient=np.asarray(room.ambient_colour) * room.ambient,
                gain=gain,
                falloff=room.falloff,
            )
        )
    return out


def generate_action(
    root: Path | str,
    preset: Preset,
    seed: int,
    spec: ActionSpec,
    sequence_specs: Sequence[ActionSpec],
) -> int:
    """Renders and writes one action (resuming its staged frames); returns the frames rendered.

    ``sequence_specs``: every action of ``spec``'s sequence (the room is built around them all).
    An action whose folder exists is left alone (0 frames).
    """
    root = Path(root)
    if layout.action_dir(root, spec.sequence, spec.name).is_dir():
        return 0
    with _single_thread():  # reproducible torch reductions (FK, projections) in any process
        return _generate_action(root, preset, seed, spec, sequence_specs)


def action_masks(arrays: dict[str, Any], kit: ActorKit, renderer: Any) -> dict[str, np.ndarray]:
    """Per view (T, 69) visibility of the action's joints (see
    :func:`~egogeom.synth.visibility.shapes_visibility`); fingers are never visible."""
    from egogeom.synth.visibility import shapes_visibility

    posed = kit.shapes.posed(arrays["T_world_link"].numpy())
    joints = arrays["joints_3d"].astype(np.float64)
    masks = {}
    for v in layout.VIEWS:
        centres = arrays["poses"][v][:, :3, 3].astype(np.float64)
        vis = shapes_visibility(
            joints,
            centres,
            arrays["in_view"][v] & kit.filled[None],
            posed,
            renderer.scene,
            kit.own_links,
            kit.joint_radius,
        )
        masks[v] = vis & kit.filled[None]
    return masks


def _generate_action(
    root: Path, preset: Preset, seed: int, spec: ActionSpec, sequence_specs: Sequence[ActionSpec]
) -> int:
    from egogeom.io.writer import ActionWriter

    kit = actor_kit(preset, seed, spec.actor)
    specs = tuple(sorted(sequence_specs, key=lambda s: s.index))
    renderer = _renderer(preset, seed, specs)
    motion = action_motion(preset, seed, spec)
    arrays = action_arrays(preset, seed, spec, motion, kit)
    writer = ActionWriter(root, spec.sequence, spec.name, jpeg_quality=preset.jpeg_quality)
    start = writer.frames_written()
    n = spec.n_frames
    masks = action_masks(arrays, kit, renderer)
    lighting = action_lighting(preset, seed, spec, renderer.room)
    T_link = arrays["T_world_link"].numpy()
    poses64 = {v: arrays["poses"][v].astype(np.float64) for v in layout.VIEWS}
    views = {v: (kit.rays[v.split("_")[1]], kit.head_hits[v.split("_")[1]]) for v in layout.VIEWS}
    rendered = 0
    for t in range(start, n):  # frames before `start` were staged by an interrupted run
        noise = _rng(seed, _NOISE, spec.actor, spec.session, spec.slot, t)
        images = renderer.render(
            kit.shapes.posed(T_link[t]),
            kit.albedo,
            [(poses64[v][t], *views[v]) for v in layout.VIEWS],
            lighting[t],
            vignetting=preset.vignetting,
            noise_std=preset.noise_std,
            rng=noise,
            rigid=kit.rigid,
        )
        writer.write_frames(t, [images])
        rendered += 1
    writer.finish(
        joints_3d=arrays["joints_3d"],
        joints_2d=arrays["joints_2d"],
        joints_cam=arrays["joints_cam"],
        masks=masks,
        poses=arrays["poses"],
        on_device_poses=arrays["on_device_poses"],
        require_images=True,
    )
    return rendered


@contextlib.contextmanager
def _single_thread() -> Iterator[None]:
    """torch on one thread (reproducible reductions); restores the caller's setting."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


# ---------------------------------------------------------------------------------------- meta
def _index_tree() -> list[list[Any]]:
    from egogeom.skeleton import FRAME69

    return FRAME69.to_index_tree()


def ensure_sequence_meta(
    root: Path | str, preset: Preset, seed: int, actor: int, session: int
) -> None:
    """Writes the sequence's ``meta`` (intrinsics, rig transforms, skeleton) unless present.

    An existing ``meta`` (an earlier run, another shard, a concurrent worker) must hold exactly
    what this one would write, else a ValueError names the file that differs.
    """
    from egogeom.io.meta import read_sequence_meta
    from egogeom.io.writer import write_sequence_meta

    root = Path(root)
    seq = sequence_name(actor, session)
    rig = actor_rig(preset, seed, actor)
    cams = {"egocam_left": rig.camera_left, "egocam_right": rig.camera_right}
    rig_T = {"egocam_left": rig.T_device_left, "egocam_right": rig.T_device_right}
    tree = _index_tree()
    if not layout.meta_dir(root, seq).is_dir():
        try:
            write_sequence_meta(root, seq, cams, rig_T, tree)
            return
        except (FileExistsError, OSError):
            if not layout.meta_dir(root, seq).is_dir():
                raise
    meta = read_sequence_meta(root, seq)
    for v in layout.VIEWS:
        intr = meta.intrinsics[v]
        K = cams[v].K.detach().double().numpy()
        d = cams[v].d.detach().double().numpy().reshape(-1)
        size = (cams[v].width, cams[v].height)
        if not (
            np.array_equal(intr.K, K)
            and np.array_equal(intr.d, d)
            and (intr.width, intr.height) == size
        ):
            raise ValueError(
                f"{layout.intrinsics_path(root, seq, v)}: differs from this configuration's camera "
                "(another seed, preset or resolution wrote this folder)"
            )
        if not np.array_equal(
            meta.T_middle_cam[v].astype(np.float64), rig_T[v].detach().double().numpy()
        ):
            raise ValueError(
                f"{layout.transform_path(root, seq, v)}: differs from this configuration's rig"
            )
    if meta.index_tree != [list(r) for r in tree]:
        raise ValueError(f"{layout.index_tree_path(root, seq)}: differs from the FRAME-69 skeleton")


def _manifest(preset: Preset, seed: int) -> dict[str, Any]:
    return {
        "generator": "egogeom.synth",
        "format_version": _FORMAT_VERSION,
        "seed": int(seed),
        "fps": preset.fps,
        "preset": preset.to_dict(),
    }


def ensure_manifest(root: Path | str, preset: Preset, seed: int) -> None:
    """Writes ``root/synth.json`` or checks that the one there has this configuration."""
    from egogeom.io.writer import atomic_write_bytes

    path = Path(root) / MANIFEST
    want = _manifest(preset, seed)
    if path.is_file():
        try:
            have = json.loads(path.read_text(encoding="utf-8"))
        except ValueError as err:
            raise ValueError(f"{path}: not a JSON file ({err})") from err
        if have != want:
            raise ValueError(
                f"{path}: this folder was generated with another configuration "
                f"(seed {have.get('seed')!r}, preset {have.get('preset')!r}); "
                "use another --out or the same options"
            )
        return
    atomic_write_bytes(path, (json.dumps(want, indent=1, sort_keys=True) + "\n").encode())


# ---------------------------------------------------------------------------------------- driver
@dataclasses.dataclass
class GenerationReport:
    """What :func:`generate_dataset` did: actions of the shard, done before (skipped), rendered
    now, frames rendered, wall seconds and per-action (sequence/name -> seconds, frames)."""

    root: Path
    n_planned: int
    n_skipped: int
    n_generated: int
    frames: int
    seconds: float
    per_action: dict[str, tuple[float, int]] = dataclasses.field(default_factory=dict)

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")


def _task(
    args: tuple[str, Preset, int, tuple[ActionSpec, ...], tuple[ActionSpec, ...]],
) -> list[tuple[str, float, int]]:
    """Renders actions of one sequence in a row (one worker keeps the actor's kit, the room
    and the sequence's motions cached across them)."""
    root, preset, seed, specs, seq_specs = args
    out = []
    for spec in specs:
        t0 = time.perf_counter()
        n = generate_action(root, preset, seed, spec, seq_specs)
        out.append((f"{spec.sequence}/{spec.name}", time.perf_counter() - t0, n))
    return out


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _worker_init() -> None:
    torch.set_num_threads(1)
    for k in _THREAD_VARS:
        os.environ.setdefault(k, "1")
    _keep_freed_memory()


def _keep_freed_memory() -> None:
    """glibc: keep freed large blocks for reuse instead of returning them to the system, so
    that the renderer's per-frame arrays (hundreds of kB each) are not page-faulted in anew on
    every allocation (a large share of the numpy time on a busy machine). No-op elsewhere."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 30)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 1 << 30)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        pass


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Spawned workers start with one BLAS / OpenMP thread (set before numpy loads there)."""
    before = {k: os.environ.get(k) for k in _THREAD_VARS}
    for k in _THREAD_VARS:
        os.environ[k] = "1"
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def generate_dataset(
    root: Path | str,
    preset: str | Preset = "tiny",
    seed: int = 0,
    *,
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    progress: bool = True,
    **overrides: Any,
) -> GenerationReport:
    """Generates (or resumes) a synthetic dataset in the FRAME layout under ``root``.

    Args:
        preset: a :data:`PRESETS` name or a :class:`Preset`; ``overrides`` replace its fields
            (e.g. ``resolution=96``, ``frames=20``, ``n_actors=2``).
        seed: the dataset seed (every random stream derives from it).
        workers: processes rendering actions in parallel (spawned; 1 = this process).
        shard: ``(k, n)``: generate only the actions with plan index ``i % n == k``.
        progress: a tqdm bar over actions with the frame rate.
    """
    cfg = get_preset(preset, **overrides)
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    ensure_manifest(root, cfg, seed)
    plan = plan_dataset(cfg, seed)
    mine = select_shard(plan, shard)
    for actor, session in dict.fromkeys((s.actor, s.session) for s in mine):
        ensure_sequence_meta(root, cfg, seed, actor, session)
    todo = [s for s in mine if not layout.action_dir(root, s.sequence, s.name).is_dir()]
    report = GenerationReport(root, len(mine), len(mine) - len(todo), 0, 0, 0.0)
    # one task per sequence (its actions in plan order), the longest first
    groups: dict[tuple[int, int], list[ActionSpec]] = {}
    for s in todo:
        groups.setdefault((s.actor, s.session), []).append(s)
    tasks = [
        (str(root), cfg, int(seed), tuple(g), _sequence_specs(plan, g[0]))
        for g in sorted(groups.values(), key=lambda g: (-sum(s.n_frames for s in g), g[0].index))
    ]
    bar = None
    if progress and todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="action", desc=f"synth {cfg.name}", dynamic_ncols=True)
    t0 = time.perf_counter()

    def record(results: list[tuple[str, float, int]]) -> None:
        for key, dt, n in results:
            report.per_action[key] = (dt, n)
            report.n_generated += 1
            report.frames += n
            if bar is not None:
                el = time.perf_counter() - t0
                bar.set_postfix(frames=report.frames, fps=f"{report.frames / max(el, 1e-9):.1f}")
                bar.update(1)

    try:
        if workers == 1 or len(tasks) <= 1:
            with _single_thread():
                for task in tasks:
                    record(_task(task))
        else:
            ctx = mp.get_context("spawn")
            with _single_threaded_children():
                pool = ctx.Pool(min(workers, len(tasks)), initializer=_worker_init)
            with pool:
                for result in pool.imap_unordered(_task, tasks, chunksize=1):
                    record(result)
    finally:
        if bar is not None:
            bar.close()
    report.seconds = time.perf_counter() - t0
    return report
