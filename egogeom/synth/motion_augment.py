"""More motion from the same clips: pure ``Clip -> Clip`` edits.

Timing (:func:`time_warp`), the mirror image (:func:`mirror`), rigid moves on the floor
(:func:`heading`, :func:`set_heading`, :func:`rotate_heading`, :func:`translate`,
:func:`scale_root`), playing clips in a row (:func:`concatenate`: root aligned at junctions,
rotations slerped over a blend window; :func:`repeat`), and new motion from old
(:func:`splice`: one clip's legs with another's upper body; :func:`perturb_joints`: smooth
per-joint angle changes; :func:`curve_path`: a heading that drifts along the action).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import torch
from torch import Tensor

from egogeom import se3
from egogeom.synth.clips import Clip, make_continuous, quat_slerp, resample
from egogeom.synth.humanoid import JOINT_NAMES
from egogeom.synth.signals import smooth_noise, soft_clip

__all__ = [
    "UPPER_JOINTS",
    "LOWER_JOINTS",
    "UPRIGHT_CLIPS",
    "HINGE_LIMITS_DEG",
    "time_warp",
    "mirror",
    "heading",
    "set_heading",
    "rotate_heading",
    "translate",
    "scale_root",
    "concatenate",
    "repeat",
    "splice",
    "perturb_joints",
    "curve_path",
]

# mirror: clip joint index of each joint's left/right twin
_MIRROR_PERM = [
    JOINT_NAMES.index(n.replace("right_", "@").replace("left_", "right_").replace("@", "left_"))
    for n in JOINT_NAMES
]

#: Joints above the spine split (the chest joint and everything it carries).
UPPER_JOINTS: tuple[str, ...] = (
    "chest",
    "neck",
    "right_shoulder",
    "right_elbow",
    "left_shoulder",
    "left_elbow",
)
#: Joints below it (with the root trajectory): the legs.
LOWER_JOINTS: tuple[str, ...] = tuple(j for j in JOINT_NAMES if j not in UPPER_JOINTS)
#: Clips with an upright, roughly level pelvis: the ones whose halves splice plausibly.
UPRIGHT_CLIPS: tuple[str, ...] = (
    "walk",
    "run",
    "jump",
    "kick",
    "punch",
    "spin",
    "spinkick",
    "dance_a",
    "dance_b",
)
#: Hinge limits (degrees) the perturbations keep: knees bend negative, elbows positive.
HINGE_LIMITS_DEG = {
    "right_knee": (-150.0, 0.0),
    "left_knee": (-150.0, 0.0),
    "right_elbow": (0.0, 150.0),
    "left_elbow": (0.0, 150.0),
}


def time_warp(
    clip: Clip,
    speed: float = 1.0,
    *,
    wobble: float = 0.0,
    rng: np.random.Generator | None = None,
    timescale: float = 1.0,
) -> Clip:
    """Plays the clip ``speed`` times faster (same fps, fewer or more frames).

    ``wobble`` > 0 makes the speed vary smoothly: ``speed * exp(wobble * noise(t))`` with
    unit-variance low-pass noise of correlation time ``timescale`` seconds (needs ``rng``).
    """
    if not speed > 0:
        raise ValueError(f"speed: expected > 0, got {speed}")
    n_max = int(math.ceil(clip.duration * clip.fps / (speed * math.exp(-3 * abs(wobble))))) + 2
    if wobble:
        if rng is None:
            raise ValueError("time_warp: wobble needs an rng")
        rate = speed * torch.exp(wobble * smooth_noise(rng, n_max, clip.fps, timescale)[:, 0])
    else:
        rate = torch.full((n_max,), float(speed), dtype=torch.float64)
    times = torch.cat([torch.zeros(1, dtype=torch.float64), torch.cumsum(rate[:-1], 0) / clip.fps])
    keep = times <= clip.duration + 1e-9
    times = times[keep]
    if times.numel() < 2:
        times = torch.tensor([0.0, clip.duration], dtype=torch.float64)
    return resample(clip, clip.fps, times=times)


def mirror(clip: Clip) -> Clip:
    """Left/right mirror image: reflection z -> -z of the world and the body (+z: the body's right).

    Positions get z negated; every rotation R becomes M R M with M = diag(1, 1, -1), i.e. the
    quaternion (w, x, y, z) becomes (w, -x, -y, z); left and right joints swap.
    """
    m = torch.tensor([1.0, -1.0, -1.0, 1.0], dtype=clip.root_rot.dtype, device=clip.root_rot.device)
    pos = clip.root_pos * torch.tensor(
        [1.0, 1.0, -1.0], dtype=clip.root_pos.dtype, device=clip.root_pos.device
    )
    return replace(
        clip,
        root_pos=pos,
        root_rot=clip.root_rot * m,
        joint_rot=clip.joint_rot[:, _MIRROR_PERM] * m,
    )


def heading(clip: Clip, frame: int | None = 0) -> Tensor:
    """Yaw (radians, about +y; 0 = facing +x) of the root: the twist of its rotation about y.

    Well defined unless the root is turned 180 degrees about a horizontal axis. ``frame=None``
    gives all frames (T,).
    """
    q = clip.root_rot if frame is None else clip.root_rot[frame]
    return se3.quaternion_twist_angle(q, 1)


def rotate_heading(clip: Clip, angle: float | Tensor, pivot: Tensor | None = None) -> Clip:
    """Rotates the whole clip about the vertical axis through ``pivot`` (default: the first root
    position), by ``angle`` radians (positive turns +x toward -z)."""
    angle = torch.as_tensor(angle, dtype=torch.float64)
    q = se3.elementary_quaternion(1, angle).to(clip.root_rot.dtype)
    if pivot is None:
        pivot = clip.root_pos[0]
    pivot = pivot * torch.tensor([1.0, 0.0, 1.0], dtype=clip.root_pos.dtype)
    pos = se3.quaternion_rotate(q.expand(clip.n_frames, 4), clip.root_pos - pivot) + pivot
    return replace(
        clip,
        root_pos=pos,
        root_rot=se3.quaternion_multiply(q.expand(clip.n_frames, 4), clip.root_rot),
    )


def set_heading(clip: Clip, angle: float, frame: int = 0) -> Clip:
    """Rotates the clip about the vertical through its first root: ``heading(frame) = angle``."""
    return rotate_heading(
        clip, torch.as_tensor(angle, dtype=torch.float64) - heading(clip, frame).double()
    )


def translate(clip: Clip, offset: Sequence[float] | Tensor) -> Clip:
    """Adds ``offset`` (3,) metres to every root position."""
    off = torch.as_tensor(offset, dtype=clip.root_pos.dtype)
    if off.shape != (3,):
        raise ValueError(f"offset: expected shape (3,), got {tuple(off.shape)}")
    return replace(clip, root_pos=clip.root_pos + off)


def scale_root(clip: Clip, factor: float) -> Clip:
    """Scales the root trajectory (height above y = 0 and horizontal travel, about the first
    frame's floor point) for a body ``factor`` times the shipped size."""
    start = clip.root_pos[0] * torch.tensor([1.0, 0.0, 1.0], dtype=clip.root_pos.dtype)
    return replace(clip, root_pos=(clip.root_pos - start) * factor + start)


def concatenate(clips: Sequence[Clip], blend_seconds: float = 0.3) -> Clip:
    """Plays clips one after another, blended over ``blend_seconds`` at each junction.

    Each next clip is turned about the vertical and moved horizontally so that its first root
    (position and heading) coincides with the previous clip's root at the start of the blend
    window (its own heights are kept); within the window positions are lerped and rotations
    slerped with a smoothstep weight. At least one frame overlaps (so a looping clip whose last
    pose equals its first joins without a duplicate frame). All clips must share one fps.
    """
    if not clips:
        raise ValueError("clips: expected at least one clip")
    fps = clips[0].fps
    if any(abs(c.fps - fps) > 1e-9 for c in clips):
        raise ValueError(f"clips: expected one fps, got {[c.fps for c in clips]}")
    out = clips[0]
    sources = list(out.sources)
    for nxt in clips[1:]:
        n = max(1, int(round(blend_seconds * fps)))
        n = min(n, out.n_frames - 1, nxt.n_frames - 1) if min(out.n_frames, nxt.n_frames) > 1 else 1
        a = out.n_frames - n
        delta = heading(out, a).double() - heading(nxt, 0).double()
        nxt = rotate_heading(nxt, delta)
        shift = (out.root_pos[a] - nxt.root_pos[0]) * torch.tensor(
            [1.0, 0.0, 1.0], dtype=out.root_pos.dtype
        )
        nxt = translate(nxt, shift)
        k = torch.arange(1, n + 1, dtype=torch.float64) / (n + 1)
        w = (k * k * (3 - 2 * k)).to(out.root_pos.dtype)
        pos = out.root_pos[a:] * (1 - w[:, None]) + nxt.root_pos[:n] * w[:, None]
        rot = quat_slerp(out.root_rot[a:], nxt.root_rot[:n], w)
        jr = quat_slerp(
            out.joint_rot[a:], nxt.joint_rot[:n], w[:, None].expand(-1, len(JOINT_NAMES))
        )
        seg = nxt._segment + len(sources)
        sources.extend(nxt.sources)
        out = replace(
            out,
            root_pos=torch.cat([out.root_pos[:a], pos, nxt.root_pos[n:]]),
            root_rot=make_continuous(torch.cat([out.root_rot[:a], rot, nxt.root_rot[n:]])),
            joint_rot=make_continuous(torch.cat([out.joint_rot[:a], jr, nxt.joint_rot[n:]])),
            segment=torch.cat([out._segment[:a], seg]),
            sources=tuple(sources),
        )
    name = "+".join(dict.fromkeys(sources)) if len(clips) > 1 else out.name
    return replace(out, name=name)


def repeat(clip: Clip, seconds: float, blend_seconds: float = 0.0) -> Clip:
    """Loops the clip (each cycle aligned to where the previous one ended) until ``seconds``."""
    n = max(1, int(math.ceil(seconds / max(clip.duration, 1e-6))))
    out = concatenate([clip] * n, blend_seconds) if n > 1 else clip
    return out.slice(0, min(out.n_frames, int(round(seconds * clip.fps)) + 1))


def splice(lower: Clip, upper: Clip) -> Clip:
    """The root trajectory and legs of ``lower`` with the spine, head and arms of ``upper``.

    The split is at the chest joint (:data:`UPPER_JOINTS` from ``upper``, relative to their
    parents as stored, so the upper body keeps its own motion relative to the pelvis). ``upper``
    is looped (blended over 0.3 s at each loop) or cut to ``lower``'s length; both need one fps.
    """
    if abs(lower.fps - upper.fps) > 1e-9:
        raise ValueError(f"splice: expected one fps, got {lower.fps} and {upper.fps}")
    n = lower.n_frames
    once = upper
    blend = 0.3 if once.n_frames > 2 * 0.3 * once.fps + 2 else 0.0
    while upper.n_frames < n:
        upper = concatenate([upper, once], blend)
    idx = [JOINT_NAMES.index(j) for j in UPPER_JOINTS]
    jr = lower.joint_rot.clone()
    up = upper.joint_rot[:n, idx].to(jr.dtype)
    # each joint in the hemisphere of the lower clip's own (continuity for later blending)
    up = torch.where((up * jr[:, idx]).sum(-1, keepdim=True) < 0, -up, up)
    jr[:, idx] = make_continuous(up)
    return replace(lower, joint_rot=jr, name=f"{lower.name}~{upper.name}")


def perturb_joints(
    clip: Clip,
    rng: np.random.Generator,
    std_deg: float = 8.0,
    *,
    timescale: float = 0.7,
    max_deg: float | None = None,
    joints: Sequence[str] | None = None,
    weight: Tensor | None = None,
) -> tuple[Clip, Tensor]:
    """Smooth random changes of joint angles: another style of the same motion.

    Every joint of ``joints`` (default: all but the neck, which
    :func:`~egogeom.synth.head_motion.add_head_motion` owns) gets a rotation ``exp(noise)`` composed
    onto its own (in its parent's frame): ``noise`` is unit-variance low-pass noise of correlation
    time ``timescale`` s times ``std_deg``, softly held within ``max_deg`` (default 2.5 std) per
    axis. Hinges (knees, elbows) get the noise on their angle and stay inside
    :data:`HINGE_LIMITS_DEG` (and never leave a clip's own range further than that). ``weight`` (T,
    12): a factor on each joint's noise per frame (e.g. 0
    for a leg whose foot is planted, so that it does not slide). Returns the clip and the
    (T, J, 3) radians added (hinges: on z).
    """
    names = [j for j in JOINT_NAMES if j != "neck"] if joints is None else list(joints)
    lim = math.radians(2.5 * std_deg if max_deg is None else max_deg)
    n = clip.n_frames
    noise = smooth_noise(rng, n, clip.fps, timescale, dims=3 * len(names))
    noise = noise.reshape(n, len(names), 3) * math.radians(std_deg)
    if lim > 0:
        noise = soft_clip(noise, -lim, lim, 0.15 * lim)
    if weight is not None:
        w = torch.as_tensor(weight, dtype=torch.float64)
        noise = noise * w[:, [JOINT_NAMES.index(j) for j in names], None]
    jr = clip.joint_rot.clone().to(torch.float64)
    added = torch.zeros(n, len(JOINT_NAMES), 3, dtype=torch.float64)
    for k, name in enumerate(names):
        i = JOINT_NAMES.index(name)
        if name in HINGE_LIMITS_DEG:
            lo, hi = (math.radians(v) for v in HINGE_LIMITS_DEG[name])
            own = se3.quaternion_twist_angle(jr[:, i], 2)
            own = torch.atan2(torch.sin(own), torch.cos(own))
            # within the limits (a frame where the clip itself exceeds one keeps its own angle
            # as that bound)
            lo_t = torch.clamp(own, max=lo)
            hi_t = torch.clamp(own, min=hi)
            new = torch.maximum(torch.minimum(own + noise[:, k, 2], hi_t), lo_t)
            added[:, i, 2] = new - own
            jr[:, i] = se3.elementary_quaternion(2, new)
        else:
            v = noise[:, k]
            ang = v.norm(dim=-1)
            axis = v / ang.clamp_min(1e-12)[:, None]
            dq = se3.quaternion_about_axis(axis, ang)
            jr[:, i] = se3.quaternion_multiply(jr[:, i], dq)
            added[:, i] = v
    return replace(clip, joint_rot=make_continuous(jr).to(clip.joint_rot.dtype)), added


def curve_path(clip: Clip, rate: Tensor, pivot: Tensor | None = None) -> Clip:
    """Turns the clip's path as it goes: ``rate`` (T,) radians per second of extra heading.

    The heading at frame t changes by the integral of ``rate`` up to t. Each frame's extra turn
    ``rate[t] / fps`` is made about ``pivot[t]`` (T, 3), a point of the original clip (default:
    the root; the motion generator passes the ankle of the stiller foot, so a planted foot
    stays where it is while the body turns over it): a straight walk becomes a curve, a clip in
    place turns on the spot; speeds, heights and the body's own motion are kept. The first
    frame is unchanged.
    """
    rate = torch.as_tensor(rate, dtype=torch.float64)
    n = clip.n_frames
    if rate.shape != (n,):
        raise ValueError(f"rate: expected shape ({n},), got {tuple(rate.shape)}")
    pos = clip.root_pos.to(torch.float64)
    piv = pos if pivot is None else torch.as_tensor(pivot, dtype=torch.float64)
    d = torch.cat([torch.zeros(1, dtype=torch.float64), rate[1:] / clip.fps])  # (T,) increments
    yaw = torch.cumsum(d, 0)
    # G_t(x) = R(yaw_t) x + o_t with o_t = o_{t-1} + R(yaw_{t-1}) (I - R(d_t)) pivot_t
    flat = piv * torch.tensor([1.0, 0.0, 1.0], dtype=torch.float64)
    step = flat - se3.quaternion_rotate(se3.elementary_quaternion(1, d), flat)
    prev = torch.cat([torch.zeros(1, dtype=torch.float64), yaw[:-1]])
    o = torch.cumsum(se3.quaternion_rotate(se3.elementary_quaternion(1, prev), step), 0)
    q = se3.elementary_quaternion(1, yaw)
    new_pos = se3.quaternion_rotate(q, pos) + o
    rot = se3.quaternion_multiply(q, clip.root_rot.to(torch.float64))
    dt = clip.root_pos.dtype
    return replace(clip, root_pos=new_pos.to(dt), root_rot=make_continuous(rot).to(dt))
