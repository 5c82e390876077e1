"""One action's motion for one actor: :func:`make_motion` chains the motion stages.

Clips (:mod:`egogeom.synth.clips`) are time-warped, mirrored and played in a row, spliced,
perturbed, scaled to the actor, turned and moved (:mod:`egogeom.synth.motion_augment`), given
head motion that keeps a headset out of the body (:mod:`egogeom.synth.head_motion`), grounded
and their planted feet put on the floor (:mod:`egogeom.synth.contact`). The result is a
:class:`Motion`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from egogeom.synth.actor import Actor
from egogeom.synth.clips import CLIP_NAMES, LOOPING_CLIPS, Clip, load_clip
from egogeom.synth.contact import ground, plant_feet
from egogeom.synth.head_motion import add_head_motion, apply_head_angles, head_clearance
from egogeom.synth.humanoid import JOINT_NAMES, LINK_NAMES, humanoid_model
from egogeom.synth.kinematics import HumanoidFK
from egogeom.synth.motion_augment import (
    concatenate,
    curve_path,
    mirror,
    perturb_joints,
    repeat,
    scale_root,
    set_heading,
    splice,
    time_warp,
    translate,
)
from egogeom.synth.signals import gauss_smooth, smooth_noise, smoothstep

if TYPE_CHECKING:
    from typing import Self

__all__ = ["Motion", "make_motion"]


@dataclass(frozen=True)
class Motion(Clip):
    """A :class:`~egogeom.synth.clips.Clip` made for one actor: scaled, augmented and grounded.

    ``head_angles``: (T, 3) the pitch, yaw, roll (radians) added at the neck; ``ground_offset``:
    (T,) the vertical shift applied to the root to put the feet on y = 0 (grounding, then the root
    drop and lift of :func:`~egogeom.synth.contact.plant_feet`); ``contacts``: (T, 2) bool, right
    and left foot planted on the floor (see :func:`~egogeom.synth.contact.plant_feet`).
    """

    actor: Actor = field(default_factory=Actor)
    head_angles: Tensor | None = None
    ground_offset: Tensor | None = None
    contacts: Tensor | None = None

    def slice(self, start: int, stop: int) -> Self:
        """Frames [start, stop), per-frame extras included."""
        out = super().slice(start, stop)
        cut = lambda x: None if x is None else x[start:stop]  # noqa: E731
        return replace(
            out,
            head_angles=cut(self.head_angles),
            ground_offset=cut(self.ground_offset),
            contacts=cut(self.contacts),
        )


def _leg_ratio(actor: Actor) -> float:
    def leg(m) -> float:
        foot = m.primitive("right_ankle")
        return -(
            m.joint("right_knee").origin[1]
            + m.joint("right_ankle").origin[1]
            + foot.centre[1]
            - foot.half_extents[1]
        )

    return leg(humanoid_model(actor)) / leg(humanoid_model(None))


def _swing_weight(clip: Clip, fk) -> Tensor:
    """(T, 12) 1 for every joint, except a leg's (hip, knee, ankle) while its foot is near the
    floor (0 within 0.2 s of that), smoothly: perturbing a leg never slides a planted foot."""
    T = fk.link_transforms(clip).to(torch.float64)
    w = torch.ones(clip.n_frames, len(JOINT_NAMES), dtype=torch.float64)
    if clip.n_frames < 2:
        return w
    heights = fk.foot_heights(T)
    for k, side in enumerate(("right", "left")):
        # the leg moves freely where its foot is over 15 cm up, not at all under 5 cm
        swing = smoothstep((heights[:, k] - 0.05) / 0.1)
        swing = -torch.nn.functional.max_pool1d(
            -torch.cat([swing[:1].expand(6), swing, swing[-1:].expand(6)])[None, None], 13, 1
        )[0, 0]
        for j in ("hip", "knee", "ankle"):
            w[:, JOINT_NAMES.index(f"{side}_{j}")] = gauss_smooth(swing, 2.0)
    return w


def _still_foot(clip: Clip, fk) -> Tensor:
    """(T, 3) per frame the ankle of the foot that moves least (the stance foot while walking)."""
    T = fk.link_transforms(clip).to(torch.float64)
    ank = T[:, [LINK_NAMES.index("right_ankle"), LINK_NAMES.index("left_ankle")], :3, 3]
    if clip.n_frames < 2:
        return ank[:, 0]
    v = torch.empty(ank.shape[:2], dtype=torch.float64)
    v[1:] = (ank[1:] - ank[:-1]).norm(dim=-1)
    v[0] = v[1]
    which = v.argmin(dim=-1)
    return ank[torch.arange(clip.n_frames), which]


def make_motion(
    rng: np.random.Generator | int,
    actor: Actor | None = None,
    clips: Sequence[str] | str | None = None,
    seconds: float | None = None,
    *,
    fps: float = 30.0,
    speed_range: tuple[float, float] = (0.85, 1.15),
    speed_wobble: float = 0.08,
    mirror_prob: float = 0.5,
    blend_seconds: float = 0.3,
    translate_range: float = 1.0,
    head_motion: bool = True,
    name: str | None = None,
    fk=None,
    camera_clearance: float = 0.04,
    camera_points: Tensor | None = None,
    upper: str | None = None,
    perturb_deg: float = 0.0,
    turn_deg: float = 0.0,
    dtype: torch.dtype = torch.float32,
    plant: bool = True,
) -> Motion:
    """One action for one actor: clips -> augmented, concatenated, head motion, grounded.

    ``clips``: clip names played in order (default: one clip drawn from
    :data:`~egogeom.synth.clips.CLIP_NAMES`); when ``seconds`` is given, the list is cycled (looping
    clips repeat) until the motion is that long, then cut. Each clip is time-warped (speed uniform
    in ``speed_range`` with a smooth wobble), mirrored with ``mirror_prob``; the whole motion is
    scaled to the actor's leg length, turned to a random heading, moved by up to ``translate_range``
    metres on the floor, given head motion (:func:`~egogeom.synth.head_motion.add_head_motion`) and
    grounded (:func:`~egogeom.synth.contact.ground`) with the actor's body. Where the head pose
    would bring a point ``camera_clearance`` metres in front of the head sphere (where a headset
    camera sits) inside the body, the added rotation is damped there (smoothly, toward the clip's
    own neck pose) and, if that is not enough, the head is lifted (pitched up by up to 45 degrees;
    without ``head_motion`` only this); ``camera_points`` (K, 3): the cameras' centres in the head
    frame to check instead of that point (see :func:`~egogeom.synth.head_motion.head_clearance`).
    ``upper``: a clip whose spine, head and arms replace the motion's
    (:func:`~egogeom.synth.motion_augment.splice`; time-warped and mirrored like the others);
    ``perturb_deg``: std of smooth per-joint angle changes
    (:func:`~egogeom.synth.motion_augment.perturb_joints`, 0: none); ``turn_deg``: std (degrees per
    second) of a smooth change of heading along the action
    (:func:`~egogeom.synth.motion_augment.curve_path`, 0: none). With ``plant`` (default) every
    planted foot is then put on the floor by leg IK (:func:`~egogeom.synth.contact.plant_feet`).
    Deterministic for a given ``rng`` seed/state. ``head_angles`` of the result holds the added
    angles after damping and lifting, ``contacts`` the (T, 2) right/left foot contacts (None without
    ``plant``).
    """
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    actor = actor or Actor()
    if clips is None:
        clips = [CLIP_NAMES[int(rng.integers(len(CLIP_NAMES)))]]
    elif isinstance(clips, str):
        clips = [clips]
    clips = list(clips)
    for c in clips:
        if c not in CLIP_NAMES:
            raise ValueError(f"clips: expected names from CLIP_NAMES, got {c!r}")
    if seconds is not None and not seconds > 0:
        raise ValueError(f"seconds: expected > 0, got {seconds}")

    def one(cname: str) -> Clip:
        c = load_clip(cname, fps, dtype=dtype)
        c = time_warp(c, float(rng.uniform(*speed_range)), wobble=speed_wobble, rng=rng)
        if rng.random() < mirror_prob:
            c = mirror(c)
        return c

    parts: list[Clip] = []
    total = 0.0
    i = 0
    while True:
        cname = clips[i % len(clips)]
        part = one(cname)
        if cname in LOOPING_CLIPS and seconds is not None and len(clips) == 1:
            part = repeat(part, seconds + 0.5)
        parts.append(part)
        total += part.duration - (blend_seconds if parts[:-1] else 0.0)
        i += 1
        if (seconds is None and i >= len(clips)) or (
            seconds is not None and total >= seconds and i >= len(clips)
        ):
            break
        if i > 1000:  # pragma: no cover - guards a zero-length loop
            break
    clip = concatenate(parts, blend_seconds)
    if seconds is not None:
        clip = clip.slice(0, min(clip.n_frames, int(round(seconds * fps)) + 1))
    if upper is not None:
        if upper not in CLIP_NAMES:
            raise ValueError(f"upper: expected a name from CLIP_NAMES, got {upper!r}")
        clip = splice(clip, one(upper))
    if perturb_deg > 0:
        clip, _ = perturb_joints(
            clip, rng, perturb_deg, weight=_swing_weight(clip, fk or HumanoidFK(actor, dtype=dtype))
        )
    clip = scale_root(clip, _leg_ratio(actor))
    if turn_deg > 0:
        rate = math.radians(turn_deg) * smooth_noise(rng, clip.n_frames, fps, 1.5)[:, 0]
        clip = curve_path(clip, rate, pivot=_still_foot(clip, fk or HumanoidFK(actor, dtype=dtype)))
    clip = set_heading(clip, float(rng.uniform(-math.pi, math.pi)))
    start = clip.root_pos[0] * torch.tensor([1.0, 0.0, 1.0], dtype=clip.root_pos.dtype)
    xz = rng.uniform(-translate_range, translate_range, size=2)
    clip = translate(clip, torch.tensor([xz[0], 0.0, xz[1]], dtype=clip.root_pos.dtype) - start)
    fk = fk or HumanoidFK(actor, dtype=dtype)
    base = clip
    if head_motion:
        _, drawn = add_head_motion(base, rng)
        drawn = drawn.to(torch.float64)
    else:
        drawn = torch.zeros(base.n_frames, 3, dtype=torch.float64)
    # where the head pose would put a head camera into an arm (or the ground-near hands of a
    # crawl), make it safer there, smoothly: the drawn head motion damped (gain 1 .. 0), then
    # the head lifted (pitch up, relative to the clip's own) by up to 45 degrees
    ladder = [(g, 0.0) for g in (1.0, 0.75, 0.5, 0.25, 0.0)] + [
        (0.0, math.radians(a)) for a in (10.0, 20.0, 30.0, 45.0)
    ]
    if not head_motion:
        ladder = ladder[4:]
    n = base.n_frames
    level = torch.full((n,), len(ladder) - 1, dtype=torch.int64)
    todo = torch.ones(n, dtype=torch.bool)
    for k, (g, lift) in enumerate(ladder[:-1]):
        added = drawn * g
        added[:, 0] += lift
        ok = (
            head_clearance(apply_head_angles(base, added), fk, points=camera_points)
            > camera_clearance
        )
        level = torch.where(todo & ok, torch.full_like(level, k), level)
        todo &= ~ok
        if not todo.any():
            break
    half = max(1, int(round(0.3 * fps)))
    pad = torch.cat([level[:1].expand(half), level, level[-1:].expand(half)]).to(torch.float64)
    level = torch.nn.functional.max_pool1d(pad[None, None], 2 * half + 1, stride=1)[0, 0].long()
    gain_t = torch.tensor([g for g, _ in ladder], dtype=torch.float64)[level]
    lift_t = torch.tensor([a for _, a in ladder], dtype=torch.float64)[level]
    gain_t = torch.minimum(gauss_smooth(gain_t, 0.1 * fps), gain_t)
    lift_t = torch.maximum(gauss_smooth(lift_t, 0.1 * fps), lift_t)
    head = drawn * gain_t[:, None]
    head[:, 0] += lift_t
    clip = apply_head_angles(base, head)
    head = head.to(clip.root_pos.dtype)
    clip, offset = ground(clip, fk)
    planted = None
    if plant:
        clip, planted = plant_feet(clip, fk)
        offset = offset - planted.root_drop + planted.lift
    return Motion(
        name=name or clip.name,
        fps=clip.fps,
        root_pos=clip.root_pos,
        root_rot=clip.root_rot,
        joint_rot=clip.joint_rot,
        sources=clip.sources,
        segment=clip.segment,
        actor=actor,
        head_angles=head,
        ground_offset=offset,
        contacts=None if planted is None else planted.contacts,
    )
