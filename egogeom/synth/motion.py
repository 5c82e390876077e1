"""Real motion capture for the synthetic data: the DeepMimic clips shipped with pybullet.

A DeepMimic frame holds 44 numbers: its duration, the root position (3, metres, y up, +x
forward), the root quaternion, then chest, neck, right hip (quaternions), right knee (angle),
right ankle, right shoulder (quaternions), right elbow (angle) and the same for the left side;
quaternions are stored w, x, y, z. :func:`load_clip` turns a file into a :class:`Clip` at a
fixed frame rate (slerp), with the four hinge angles stored as quaternions about +z so that
every joint blends, mirrors and resamples the same way.

Augmentation (all pure functions, ``Clip -> Clip``): :func:`time_warp`, :func:`mirror`,
:func:`set_heading`, :func:`rotate_heading`, :func:`translate`, :func:`scale_root`,
:func:`concatenate` (root aligned at junctions, rotations slerped over a blend window) and
:func:`add_head_motion` (smooth random neck rotation within physiological limits).
:func:`make_motion` chains them for one actor and grounds the result (feet on y = 0), then
:func:`plant_feet` detects foot contacts and puts each planted foot on the floor by leg IK.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from egogeom.synth.humanoid import JOINT_NAMES, Actor, _require

if TYPE_CHECKING:
    from typing import Self

__all__ = [
    "CLIP_NAMES",
    "LOOPING_CLIPS",
    "Clip",
    "Motion",
    "clip_path",
    "load_clip",
    "resample",
    "time_warp",
    "mirror",
    "heading",
    "set_heading",
    "rotate_heading",
    "translate",
    "scale_root",
    "concatenate",
    "repeat",
    "smooth_noise",
    "add_head_motion",
    "apply_head_angles",
    "head_clearance",
    "ground",
    "foot_contacts",
    "FootPlant",
    "plant_feet",
    "make_motion",
    "quat_mul",
    "quat_conj",
    "quat_slerp",
    "quat_from_axis_angle",
    "quat_rotate",
    "HEAD_LIMITS_DEG",
    "UPPER_JOINTS",
    "LOWER_JOINTS",
    "UPRIGHT_CLIPS",
    "HINGE_LIMITS_DEG",
    "splice",
    "perturb_joints",
    "curve_path",
]

#: The 15 DeepMimic humanoid clips of ``pybullet_data/data/motions`` (``humanoid3d_<name>.txt``).
CLIP_NAMES: tuple[str, ...] = (
    "walk",
    "run",
    "jump",
    "kick",
    "punch",
    "spin",
    "spinkick",
    "dance_a",
    "dance_b",
    "cartwheel",
    "crawl",
    "roll",
    "backflip",
    "getup_faceup",
    "getup_facedown",
)
#: Clips whose file says ``"Loop": "wrap"`` and that actually cycle (pose at the end = start).
LOOPING_CLIPS: frozenset[str] = frozenset({"walk", "run", "crawl", "dance_b"})

# mirror: clip joint index of each joint's left/right twin
_MIRROR_PERM = [
    JOINT_NAMES.index(n.replace("right_", "@").replace("left_", "right_").replace("@", "left_"))
    for n in JOINT_NAMES
]
NECK = JOINT_NAMES.index("neck")

#: Limits (degrees) of the head relative to the torso at the neck: pitch (about +z, positive
#: looks up), yaw (about +y, positive turns left), roll (about +x). Flexion 60, extension 50,
#: rotation 70, lateral bend 35: inside the adult range of motion, away from its ends.
HEAD_LIMITS_DEG = {"pitch": (-60.0, 50.0), "yaw": (-70.0, 70.0), "roll": (-35.0, 35.0)}


# ----------------------------------------------------------------------------------------------
# Quaternions (w, x, y, z)


def quat_mul(a: Tensor, b: Tensor) -> Tensor:
    """Hamilton product: (..., 4) x (..., 4) -> (..., 4); ``R(a b) = R(a) R(b)``."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def quat_conj(q: Tensor) -> Tensor:
    """(..., 4) -> (..., 4) conjugate (inverse of a unit quaternion)."""
    return q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype, device=q.device)


def quat_normalize(q: Tensor) -> Tensor:
    return q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def quat_from_axis_angle(axis: Tensor, angle: Tensor) -> Tensor:
    """axis: (..., 3) unit, angle: (...) radians -> (..., 4)."""
    half = 0.5 * angle
    return torch.cat([torch.cos(half)[..., None], torch.sin(half)[..., None] * axis], dim=-1)


def quat_rotate(q: Tensor, v: Tensor) -> Tensor:
    """Rotates v: (..., 3) by q: (..., 4)."""
    qv = q[..., 1:]
    t = 2.0 * torch.cross(qv, v, dim=-1)
    return v + q[..., :1] * t + torch.cross(qv, t, dim=-1)


def quat_slerp(a: Tensor, b: Tensor, t: Tensor) -> Tensor:
    """Shortest-arc spherical interpolation; a, b: (..., 4), t: (...) in [0, 1] -> (..., 4).

    Falls back to normalised lerp when a and b (nearly) coincide, so no division by ~0.
    """
    t = t[..., None]
    d = (a * b).sum(-1, keepdim=True)
    b = torch.where(d < 0, -b, b)
    d = d.abs().clamp(max=1.0)
    theta = torch.acos(d)
    sin = torch.sin(theta)
    near = sin < 1e-6
    safe = torch.where(near, torch.ones_like(sin), sin)
    wa = torch.where(near, 1.0 - t, torch.sin((1.0 - t) * theta) / safe)
    wb = torch.where(near, t, torch.sin(t * theta) / safe)
    return quat_normalize(wa * a + wb * b)


def _yaw_quat(angle: Tensor) -> Tensor:
    """Rotation about world +y; angle: (...) -> (..., 4)."""
    z = torch.zeros_like(angle)
    half = 0.5 * angle
    return torch.stack([torch.cos(half), z, torch.sin(half), z], dim=-1)


# ----------------------------------------------------------------------------------------------
# Clips


@dataclass(frozen=True)
class Clip:
    """A pose sequence of the DeepMimic humanoid at a fixed frame rate.

    ``root_pos``: (T, 3) metres in the world (y up); ``root_rot``: (T, 4) w, x, y, z rotation of
    the root link (``T_world_root``); ``joint_rot``: (T, 12, 4) rotation of each joint's child
    link relative to its parent, in :data:`~egogeom.synth.humanoid.JOINT_NAMES` order (hinges
    are rotations about +z). ``segment``: (T,) index into ``sources`` of the clip each frame
    comes from (the later one inside a blend window).
    """

    name: str
    fps: float
    root_pos: Tensor
    root_rot: Tensor
    joint_rot: Tensor
    sources: tuple[str, ...] = ()
    segment: Tensor | None = None

    def __post_init__(self) -> None:
        T = self.root_pos.shape[0]
        if (
            self.root_pos.shape != (T, 3)
            or self.root_rot.shape != (T, 4)
            or self.joint_rot.shape != (T, len(JOINT_NAMES), 4)
        ):
            raise ValueError(
                f"Clip {self.name!r}: expected root_pos (T, 3), root_rot (T, 4), "
                f"joint_rot (T, 12, 4), got {tuple(self.root_pos.shape)}, "
                f"{tuple(self.root_rot.shape)}, {tuple(self.joint_rot.shape)}"
            )
        if not self.fps > 0:
            raise ValueError(f"Clip {self.name!r}: fps must be positive, got {self.fps}")
        if not self.sources:
            object.__setattr__(self, "sources", (self.name,))
        if self.segment is None:
            object.__setattr__(
                self, "segment", torch.zeros(T, dtype=torch.long, device=self.root_pos.device)
            )

    @property
    def n_frames(self) -> int:
        return int(self.root_pos.shape[0])

    @property
    def _segment(self) -> Tensor:
        """``segment``, which ``__post_init__`` fills when it is not given."""
        if self.segment is None:  # pragma: no cover - __post_init__ always sets it
            raise RuntimeError(f"Clip {self.name!r}: segment was never filled")
        return self.segment

    @property
    def duration(self) -> float:
        """Seconds spanned from the first to the last frame."""
        return (self.n_frames - 1) / self.fps

    def slice(self, start: int, stop: int) -> Self:
        """Frames [start, stop)."""
        return replace(
            self,
            root_pos=self.root_pos[start:stop],
            root_rot=self.root_rot[start:stop],
            joint_rot=self.joint_rot[start:stop],
            segment=self._segment[start:stop],
        )


@dataclass(frozen=True)
class Motion(Clip):
    """A :class:`Clip` made for one actor: scaled to its body, augmented and grounded.

    ``head_angles``: (T, 3) the pitch, yaw, roll (radians) added at the neck;
    ``ground_offset``: (T,) the vertical shift applied to the root to put the feet on y = 0
    (grounding, then the root drop and lift of :func:`plant_feet`); ``contacts``: (T, 2) bool,
    right and left foot planted on the floor (see :func:`plant_feet`).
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


def clip_path(name: str) -> Path:
    """Path of ``pybullet_data/data/motions/humanoid3d_<name>.txt``."""
    if name not in CLIP_NAMES:
        raise ValueError(f"clip name: expected one of {', '.join(CLIP_NAMES)}, got {name!r}")
    pybullet_data = _require("pybullet_data")
    return Path(pybullet_data.getDataPath()) / "data" / "motions" / f"humanoid3d_{name}.txt"


@functools.lru_cache(maxsize=32)
def _read_frames(name: str) -> np.ndarray:
    path = clip_path(name)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        frames = np.asarray(data["Frames"], dtype=np.float64)
    except (OSError, ValueError, KeyError) as err:
        raise ValueError(f"{path}: not a DeepMimic motion file ({err})") from err
    if frames.ndim != 2 or frames.shape[1] != 44 or frames.shape[0] < 2:
        raise ValueError(f"{path}: expected (T >= 2, 44) frames, got {frames.shape}")
    frames.setflags(write=False)
    return frames


def _frames_to_arrays(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Frames (T, 44) -> times (T,), root_pos (T, 3), root_rot (T, 4), joint_rot (T, 12, 4)."""
    times = np.concatenate([[0.0], np.cumsum(frames[:-1, 0])])
    root_pos = frames[:, 1:4]
    root_rot = frames[:, 4:8]
    joints = []
    col = 8
    for name in JOINT_NAMES:
        if name.endswith("knee") or name.endswith("elbow"):
            a = frames[:, col]
            q = np.stack(
                [np.cos(a / 2), np.zeros_like(a), np.zeros_like(a), np.sin(a / 2)], axis=-1
            )
            col += 1
        else:
            q = frames[:, col : col + 4]
            col += 4
        joints.append(q)
    assert col == 44
    joint_rot = np.stack(joints, axis=1)
    return times, root_pos, root_rot, joint_rot


def _continuous(q: Tensor) -> Tensor:
    """Flips quaternion signs along the time axis 0 so that neighbours lie in one hemisphere."""
    if q.shape[0] < 2:
        return q
    d = (q[1:] * q[:-1]).sum(-1)
    flips = torch.cumprod(torch.where(d < 0, -1.0, 1.0).to(q.dtype), dim=0)
    sign = torch.cat([torch.ones_like(flips[:1]), flips], dim=0)
    return q * sign[..., None]


def _sample(
    times: Tensor, pos: Tensor, rot: Tensor, joints: Tensor, t: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """Linear (positions) / slerp (rotations) sampling at times t (clamped to the range)."""
    t = t.clamp(times[0], times[-1])
    i1 = torch.searchsorted(times, t, right=True).clamp(1, times.shape[0] - 1)
    i0 = i1 - 1
    w = ((t - times[i0]) / (times[i1] - times[i0]).clamp_min(1e-12)).clamp(0.0, 1.0)
    p = pos[i0] + w[:, None] * (pos[i1] - pos[i0])
    r = quat_slerp(rot[i0], rot[i1], w)
    j = quat_slerp(joints[i0], joints[i1], w[:, None].expand(-1, joints.shape[1]))
    return p, r, j


def resample(clip: Clip, fps: float, *, times: Tensor | None = None) -> Clip:
    """The clip at a new frame rate (positions linear, rotations slerp), same duration.

    ``times``: optional (T',) sample times in seconds of the source clip instead of a regular
    grid (used by :func:`time_warp`).
    """
    src = torch.arange(clip.n_frames, dtype=torch.float64, device=clip.root_pos.device) / clip.fps
    if times is None:
        n = int(math.floor(clip.duration * fps + 1e-6)) + 1
        times = torch.arange(n, dtype=torch.float64, device=src.device) / fps
    t = times.to(torch.float64)
    pos, rot, jr = _sample(
        src, clip.root_pos.double(), clip.root_rot.double(), clip.joint_rot.double(), t
    )
    idx = (
        torch.searchsorted(src, t.clamp(src[0], src[-1]), right=True).clamp(1, clip.n_frames - 1)
        - 1
    )
    dt = clip.root_pos.dtype
    return replace(
        clip,
        fps=float(fps),
        root_pos=pos.to(dt),
        root_rot=rot.to(dt),
        joint_rot=jr.to(dt),
        segment=clip._segment[idx],
    )


def load_clip(name: str, fps: float = 30.0, *, dtype: torch.dtype = torch.float32) -> Clip:
    """One DeepMimic clip (see :data:`CLIP_NAMES`) resampled to ``fps`` by slerp.

    Quaternions are normalised and made continuous in time (no sign flips between frames).
    The root position is the clip's own (not grounded, the shipped body size).
    """
    frames = _read_frames(name)
    times, root_pos, root_rot, joint_rot = _frames_to_arrays(frames)
    times_t = torch.from_numpy(times)
    pos = torch.from_numpy(root_pos.copy())
    rot = _continuous(quat_normalize(torch.from_numpy(root_rot.copy())))
    jr = _continuous(quat_normalize(torch.from_numpy(joint_rot.copy())))
    n = int(math.floor(times[-1] * fps + 1e-6)) + 1
    t = torch.arange(n, dtype=torch.float64) / fps
    p, r, j = _sample(times_t, pos, rot, jr, t)
    return Clip(
        name=name,
        fps=float(fps),
        root_pos=p.to(dtype),
        root_rot=_continuous(r).to(dtype),
        joint_rot=_continuous(j).to(dtype),
    )


# ----------------------------------------------------------------------------------------------
# Augmentation


def smooth_noise(
    rng: np.random.Generator, n: int, fps: float, timescale: float = 0.8, dims: int = 1
) -> Tensor:
    """(n, dims) float64 stationary Gaussian noise of unit variance, low-passed.

    White noise convolved with a Gaussian kernel of standard deviation ``timescale`` seconds
    and divided by the kernel's L2 norm, so every sample has variance exactly 1.
    """
    sigma = max(timescale * fps, 1e-3)
    half = int(math.ceil(3.0 * sigma))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k /= np.sqrt((k * k).sum())
    white = rng.standard_normal((n + 2 * half, dims))
    out = np.stack([np.convolve(white[:, d], k, mode="valid") for d in range(dims)], axis=-1)
    return torch.from_numpy(out[:n])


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
    return 2.0 * torch.atan2(q[..., 2], q[..., 0])


def rotate_heading(clip: Clip, angle: float | Tensor, pivot: Tensor | None = None) -> Clip:
    """Rotates the whole clip about the vertical axis through ``pivot`` (default: the first root
    position), by ``angle`` radians (positive turns +x toward -z)."""
    angle = torch.as_tensor(angle, dtype=torch.float64)
    q = _yaw_quat(angle).to(clip.root_rot.dtype)
    if pivot is None:
        pivot = clip.root_pos[0]
    pivot = pivot * torch.tensor([1.0, 0.0, 1.0], dtype=clip.root_pos.dtype)
    pos = quat_rotate(q.expand(clip.n_frames, 4), clip.root_pos - pivot) + pivot
    return replace(clip, root_pos=pos, root_rot=quat_mul(q.expand(clip.n_frames, 4), clip.root_rot))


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
            root_rot=_continuous(torch.cat([out.root_rot[:a], rot, nxt.root_rot[n:]])),
            joint_rot=_continuous(torch.cat([out.joint_rot[:a], jr, nxt.joint_rot[n:]])),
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


def _euler_yzx(q: Tensor) -> Tensor:
    """(..., 4) -> (..., 3) (yaw a, pitch b, roll c) with R = Ry(a) Rz(b) Rx(c)."""
    from egogeom.synth.humanoid import _quat_to_matrix

    r = _quat_to_matrix(q.double())
    b = torch.atan2(r[..., 1, 0], torch.sqrt(r[..., 0, 0] ** 2 + r[..., 2, 0] ** 2))
    a = torch.atan2(-r[..., 2, 0], r[..., 0, 0])
    c = torch.atan2(-r[..., 1, 2], r[..., 1, 1])
    return torch.stack([a, b, c], dim=-1)


def _quat_yzx(angles: Tensor) -> Tensor:
    """Inverse of :func:`_euler_yzx`: (..., 3) -> (..., 4)."""
    ex = torch.tensor([1.0, 0.0, 0.0], dtype=angles.dtype)
    ey = torch.tensor([0.0, 1.0, 0.0], dtype=angles.dtype)
    ez = torch.tensor([0.0, 0.0, 1.0], dtype=angles.dtype)
    a, b, c = angles.unbind(-1)
    return quat_mul(
        quat_mul(quat_from_axis_angle(ey, a), quat_from_axis_angle(ez, b)),
        quat_from_axis_angle(ex, c),
    )


def _soft_clip(x: Tensor, lo: float, hi: float, softness: float) -> Tensor:
    """Identity well inside [lo, hi], smooth saturation at the ends (softplus of width softness)."""
    sp = torch.nn.functional.softplus
    return lo + softness * (sp((x - lo) / softness) - sp((x - hi) / softness))


def add_head_motion(
    clip: Clip,
    rng: np.random.Generator,
    *,
    pitch_mean: float = math.radians(-19.0),
    pitch_std: float = math.radians(20.0),
    yaw_std: float = math.radians(25.0),
    roll_std: float = math.radians(6.0),
    timescale: float = 0.8,
) -> tuple[Clip, Tensor]:
    """Natural head motion relative to the torso, through the neck joint.

    Smooth random pitch (negative looks down, mean ``pitch_mean``), yaw (positive turns left)
    and roll, unit-variance low-pass noise of correlation time ``timescale`` seconds scaled by
    the stds, added to the clip's own neck angles (decomposed as ``Ry(yaw) Rz(pitch) Rx(roll)``
    in the chest frame) and softly held inside :data:`HEAD_LIMITS_DEG`. Returns the new clip and
    the added (T, 3) pitch, yaw, roll in radians (before limiting).
    """
    n = clip.n_frames
    noise = smooth_noise(rng, n, clip.fps, timescale, dims=3)
    added = torch.stack(
        [pitch_mean + pitch_std * noise[:, 0], yaw_std * noise[:, 1], roll_std * noise[:, 2]],
        dim=-1,
    )  # pitch, yaw, roll
    return apply_head_angles(clip, added), added.to(clip.root_pos.dtype)


def apply_head_angles(clip: Clip, added: Tensor, gain: Tensor | None = None) -> Clip:
    """Adds (T, 3) pitch, yaw, roll (radians, times an optional (T,) ``gain``) to the clip's own
    neck angles and softly holds the result inside :data:`HEAD_LIMITS_DEG`."""
    added = added.to(torch.float64)
    if gain is not None:
        added = added * gain.to(torch.float64)[:, None]
    own = _euler_yzx(clip.joint_rot[:, NECK])  # yaw, pitch, roll
    soft = math.radians(4.0)
    lim = {k: (math.radians(a), math.radians(b)) for k, (a, b) in HEAD_LIMITS_DEG.items()}
    total = torch.stack(
        [
            _soft_clip(own[:, 0] + added[:, 1], *lim["yaw"], soft),
            _soft_clip(own[:, 1] + added[:, 0], *lim["pitch"], soft),
            _soft_clip(own[:, 2] + added[:, 2], *lim["roll"], soft),
        ],
        dim=-1,
    )
    q = _quat_yzx(total).to(clip.joint_rot.dtype)
    jr = clip.joint_rot.clone()
    jr[:, NECK] = _continuous(q)
    return replace(clip, joint_rot=jr)


# ----------------------------------------------------------------------------------------------
# More motion from the same clips: splicing, joint perturbations, curved paths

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
    jr[:, idx] = _continuous(up)
    return replace(lower, joint_rot=jr, name=f"{lower.name}~{upper.name}")


def _hinge_quat(angle: Tensor) -> Tensor:
    z = torch.zeros_like(angle)
    return torch.stack([torch.cos(0.5 * angle), z, z, torch.sin(0.5 * angle)], dim=-1)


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

    Every joint of ``joints`` (default: all but the neck, which :func:`add_head_motion` owns)
    gets a rotation ``exp(noise)`` composed onto its own (in its parent's frame): ``noise`` is
    unit-variance low-pass noise of correlation time ``timescale`` s times ``std_deg``, softly
    held within ``max_deg`` (default 2.5 std) per axis. Hinges (knees, elbows) get the noise on
    their angle and stay inside :data:`HINGE_LIMITS_DEG` (and never leave a clip's own range
    further than that). ``weight`` (T, 12): a factor on each joint's noise per frame (e.g. 0
    for a leg whose foot is planted, so that it does not slide). Returns the clip and the
    (T, J, 3) radians added (hinges: on z).
    """
    names = [j for j in JOINT_NAMES if j != "neck"] if joints is None else list(joints)
    lim = math.radians(2.5 * std_deg if max_deg is None else max_deg)
    n = clip.n_frames
    noise = smooth_noise(rng, n, clip.fps, timescale, dims=3 * len(names))
    noise = noise.reshape(n, len(names), 3) * math.radians(std_deg)
    if lim > 0:
        noise = _soft_clip(noise, -lim, lim, 0.15 * lim)
    if weight is not None:
        w = torch.as_tensor(weight, dtype=torch.float64)
        noise = noise * w[:, [JOINT_NAMES.index(j) for j in names], None]
    jr = clip.joint_rot.clone().to(torch.float64)
    added = torch.zeros(n, len(JOINT_NAMES), 3, dtype=torch.float64)
    for k, name in enumerate(names):
        i = JOINT_NAMES.index(name)
        if name in HINGE_LIMITS_DEG:
            lo, hi = (math.radians(v) for v in HINGE_LIMITS_DEG[name])
            own = 2.0 * torch.atan2(jr[:, i, 3], jr[:, i, 0])
            own = torch.atan2(torch.sin(own), torch.cos(own))
            # within the limits (a frame where the clip itself exceeds one keeps its own angle
            # as that bound)
            lo_t = torch.clamp(own, max=lo)
            hi_t = torch.clamp(own, min=hi)
            new = torch.maximum(torch.minimum(own + noise[:, k, 2], hi_t), lo_t)
            added[:, i, 2] = new - own
            jr[:, i] = _hinge_quat(new)
        else:
            v = noise[:, k]
            ang = v.norm(dim=-1)
            axis = v / ang.clamp_min(1e-12)[:, None]
            dq = quat_from_axis_angle(axis, ang)
            jr[:, i] = quat_mul(jr[:, i], dq)
            added[:, i] = v
    return replace(clip, joint_rot=_continuous(jr).to(clip.joint_rot.dtype)), added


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
    step = flat - quat_rotate(_yaw_quat(d), flat)
    prev = torch.cat([torch.zeros(1, dtype=torch.float64), yaw[:-1]])
    o = torch.cumsum(quat_rotate(_yaw_quat(prev), step), 0)
    q = _yaw_quat(yaw)
    new_pos = quat_rotate(q, pos) + o
    rot = quat_mul(q, clip.root_rot.to(torch.float64))
    dt = clip.root_pos.dtype
    return replace(clip, root_pos=new_pos.to(dt), root_rot=_continuous(rot).to(dt))


# ----------------------------------------------------------------------------------------------
# Grounding and whole motions


def _gauss_smooth(x: Tensor, sigma: float) -> Tensor:
    """Gaussian smoothing along axis 0 with edge replication; sigma in samples."""
    if sigma <= 0 or x.shape[0] < 2:
        return x
    half = int(math.ceil(3 * sigma))
    k = torch.exp(-0.5 * (torch.arange(-half, half + 1, dtype=x.dtype) / sigma) ** 2)
    k = k / k.sum()
    pad = torch.cat([x[:1].expand(half), x, x[-1:].expand(half)])
    return torch.nn.functional.conv1d(pad[None, None], k[None, None])[0, 0]


def ground_offset(
    lowest: Tensor,
    fps: float,
    *,
    window_seconds: float = 1.0,
    contact_margin: float = 0.04,
    smooth_seconds: float = 0.1,
) -> Tensor:
    """(T,) vertical shift that puts the body on the floor, from its per-frame lowest point (T,).

    A frame is in contact when its lowest point is within ``contact_margin`` of the lowest point
    of the surrounding ``window_seconds``; contact frames are shifted to touch y = 0, frames in
    flight get the shift interpolated between the contacts around them (so jumps keep their
    arc); the shift is smoothed over ``smooth_seconds`` and finally raised where needed so that
    no point of the body is below the floor.
    """
    h = lowest.to(torch.float64)
    n = h.shape[0]
    half = max(1, int(round(0.5 * window_seconds * fps)))
    pad = torch.cat([h[:1].expand(half), h, h[-1:].expand(half)])
    local_min = -torch.nn.functional.max_pool1d(-pad[None, None], 2 * half + 1, stride=1)[0, 0]
    contact = h <= local_min + contact_margin
    idx = torch.arange(n, dtype=torch.float64)
    ci = idx[contact]
    target = -h[contact]
    # linear interpolation of the contact shifts across flight frames (held at the ends)
    j = torch.searchsorted(ci, idx).clamp(1, max(ci.numel() - 1, 1))
    if ci.numel() == 1:
        offset = target.expand(n).clone()
    else:
        x0, x1 = ci[j - 1], ci[j]
        w = ((idx - x0) / (x1 - x0).clamp_min(1e-9)).clamp(0.0, 1.0)
        offset = target[j - 1] * (1 - w) + target[j] * w
    offset = _gauss_smooth(offset, smooth_seconds * fps)
    offset = torch.maximum(offset, -h)  # never below the floor
    return offset.to(lowest.dtype)


def ground(clip: Clip, fk, **kwargs) -> tuple[Clip, Tensor]:
    """Shifts ``clip`` vertically so that the body of ``fk`` (a HumanoidFK) stands on y = 0.

    Returns the grounded clip and the (T,) applied offset (see :func:`ground_offset`).
    """
    T = fk.link_transforms(clip)
    offset = ground_offset(fk.lowest_point(T), clip.fps, **kwargs).to(clip.root_pos.dtype)
    pos = clip.root_pos.clone()
    pos[:, 1] = pos[:, 1] + offset.to(pos.device)
    return replace(clip, root_pos=pos), offset


def head_clearance(clip: Clip, fk, offset: float = 0.0, points: Tensor | None = None) -> Tensor:
    """(T,) exact distance from the point ``offset`` m in front of the head sphere to the rest of
    the body (every shape but the head), from :class:`~egogeom.synth.humanoid.HumanoidFK` ``fk``.

    ``points`` (K, 3): instead, points fixed in the head frame (axes of the ``neck`` link, origin
    at the head centre; e.g. a headset's camera centres): the least distance of any of them.
    """
    from egogeom.synth.body import _tensors, primitive_signed_distance

    T = fk.link_transforms(clip)
    head = fk.head(clip, T)
    if points is None:
        point = (head.centre + (head.radius + offset) * head.forward)[:, None]
    else:
        P = torch.as_tensor(points, dtype=T.dtype)
        Th = head.T_world_head
        point = (Th[:, None, :3, :3] @ P[None, :, :, None])[..., 0] + Th[:, None, :3, 3]
    prims = tuple(
        p for p in fk.model.all_primitives if not (p.link == "neck" and p.kind == "sphere")
    )
    d = primitive_signed_distance(point, T, _tensors(prims, T.dtype, T.device))
    return d.min(dim=-1).values.min(dim=-1).values


def _leg_ratio(actor: Actor) -> float:
    from egogeom.synth.humanoid import humanoid_model

    def leg(m) -> float:
        foot = m.primitive("right_ankle")
        return -(
            m.joint("right_knee").origin[1]
            + m.joint("right_ankle").origin[1]
            + foot.centre[1]
            - foot.half_extents[1]
        )

    return leg(humanoid_model(actor)) / leg(humanoid_model(None))


# ----------------------------------------------------------------------------------------------
# Foot contacts and leg IK


def _runs(mask: Tensor) -> tuple[Tensor, Tensor]:
    """Run labels along axis 0 of a (T, ...) bool mask: (T, ...) run id (one count per change
    of value, so True and False runs both get ids) and (T, ...) length of each frame's run."""
    change = torch.ones_like(mask)
    change[1:] = mask[1:] != mask[:-1]
    rid = torch.cumsum(change.to(torch.int64), dim=0) - 1  # 0, 1, ... per column
    flat = (
        rid
        + torch.arange(mask[0].numel(), device=mask.device).reshape(mask.shape[1:]) * mask.shape[0]
    )
    counts = torch.bincount(flat.reshape(-1), minlength=mask.numel())
    return rid, counts[flat]


def foot_contacts(
    height: Tensor,
    speed: Tensor,
    fps: float,
    *,
    on_height: float = 0.09,
    off_height: float = 0.11,
    on_speed: float = 0.30,
    off_speed: float = 0.45,
    min_seconds: float = 0.05,
    gap_seconds: float = 0.07,
) -> Tensor:
    """(T, F) bool foot contacts from each foot's lowest-point ``height`` and ``speed`` (T, F).

    Hysteresis: a contact is a run of frames with ``height < off_height`` and ``speed <
    off_speed`` that holds at least one frame with ``height < on_height`` and ``speed <
    on_speed``. Gaps between contacts up to ``gap_seconds`` are filled, then contacts shorter
    than ``min_seconds`` dropped. Heights in metres above the floor, speeds in m/s.
    """
    loose = (height < off_height) & (speed < off_speed)
    strict = loose & (height < on_height) & (speed < on_speed)
    rid, _ = _runs(loose)
    n_ids = int(rid.max()) + 1 if rid.numel() else 1
    cols = torch.arange(loose[0].numel(), device=loose.device).reshape(loose.shape[1:])
    flat = rid + cols * n_ids
    hit = torch.zeros(n_ids * loose[0].numel(), dtype=torch.bool, device=loose.device)
    hit = hit.index_put((flat.reshape(-1),), strict.reshape(-1), accumulate=True)
    c = loose & hit[flat]
    # fill short gaps (not at the ends: a gap there is no gap between two contacts)
    rid, length = _runs(c)
    first = rid == 0
    last = rid == rid.max(dim=0, keepdim=True).values
    c = c | (~c & ~first & ~last & (length <= round(gap_seconds * fps)))
    _, length = _runs(c)
    return c & (length >= max(1, round(min_seconds * fps)))


def _smoothstep(x: Tensor) -> Tensor:
    x = x.clamp(0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _ramped(contact: Tensor, value: Tensor, ramp: int) -> tuple[Tensor, Tensor]:
    """Contact weight (T, F) in [0, 1] (1 in contact, smoothstep ramps of ``ramp`` frames on
    either side) and ``value`` (T, F) held from the nearest contact frame on each side, blended
    by those ramps (exactly ``value`` in contact)."""
    T = contact.shape[0]
    idx = torch.arange(T, device=contact.device)[:, None].expand_as(contact)
    prev = torch.where(contact, idx, torch.full_like(idx, -(10**9))).cummax(dim=0).values
    nxt = (
        torch.where(contact, idx, torch.full_like(idx, 10**9)).flip(0).cummin(dim=0).values.flip(0)
    )
    w_p = _smoothstep(1.0 - (idx - prev).to(value.dtype) / (ramp + 1))
    w_n = _smoothstep(1.0 - (nxt - idx).to(value.dtype) / (ramp + 1))
    v_p = value.gather(0, prev.clamp(0, T - 1))
    v_n = value.gather(0, nxt.clamp(0, T - 1))
    s = w_p + w_n
    blend = (w_p * v_p + w_n * v_n) / torch.where(s > 0, s, torch.ones_like(s))
    w = torch.maximum(w_p, w_n)
    return w, torch.where(contact, value, w * blend)


def _interp_gaps(mask: Tensor, value: Tensor, max_gap: int, ramp: int) -> Tensor:
    """value (T,) where mask (T,) holds; across gaps of at most ``max_gap`` frames between two
    such frames linearly interpolated, elsewhere faded out over ``ramp`` frames (smoothstep)."""
    T = mask.shape[0]
    idx = torch.arange(T, device=mask.device)
    prev = torch.where(mask, idx, torch.full_like(idx, -(10**9))).cummax(dim=0).values
    nxt = torch.where(mask, idx, torch.full_like(idx, 10**9)).flip(0).cummin(dim=0).values.flip(0)
    v_p, v_n = value[prev.clamp(0, T - 1)], value[nxt.clamp(0, T - 1)]
    span = (nxt - prev).to(value.dtype)
    w = ((idx - prev).to(value.dtype) / span.clamp_min(1.0)).clamp(0.0, 1.0)
    inner = v_p * (1 - w) + v_n * w
    w_p = _smoothstep(1.0 - (idx - prev).to(value.dtype) / (ramp + 1))
    w_n = _smoothstep(1.0 - (nxt - idx).to(value.dtype) / (ramp + 1))
    faded = torch.maximum(w_p * v_p, w_n * v_n)
    short = (prev >= 0) & (nxt < T) & (span - 1 <= max_gap)
    return torch.where(mask, value, torch.where(short, inner, faded))


def _cover(x: Tensor, half: int) -> Tensor:
    """A smooth upper envelope of x (T,) >= 0: max filter of ``half`` frames each side, then a
    Gaussian of sigma half/3 (so it never drops under x)."""
    if half < 1 or x.shape[0] < 2:
        return x
    pad = torch.cat([x[:1].expand(half), x, x[-1:].expand(half)])
    m = torch.nn.functional.max_pool1d(pad[None, None], 2 * half + 1, stride=1)[0, 0]
    return torch.maximum(_gauss_smooth(m, half / 3.0), x)


@dataclass(frozen=True)
class FootPlant:
    """What :func:`plant_feet` did, per frame: ``contacts`` (T, 2) bool right/left foot on the
    floor; ``weight`` (T, 2) contact weight with the blend ramps; ``root_drop`` (T,) metres the
    root was lowered so planted feet reach; ``lift`` (T,) metres it was raised again where the
    new pose touched below the floor; ``miss`` (T, 2) metres between each ankle and its IK
    target (0 where the leg was left alone), before the lift."""

    contacts: Tensor
    weight: Tensor
    root_drop: Tensor
    lift: Tensor
    miss: Tensor


def _foot_corners(fk) -> Tensor:
    """(2, 8, 3) corners of the right and left foot boxes in their ankle link frames, float64."""
    signs = torch.tensor(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=torch.float64
    )
    out = []
    for side in ("right", "left"):
        b = fk.model.primitive(f"{side}_ankle")
        R = torch.tensor(b.rotation, dtype=torch.float64)
        he = signs * torch.tensor(b.half_extents, dtype=torch.float64)
        out.append(torch.tensor(b.centre, dtype=torch.float64) + he @ R.T)
    return torch.stack(out)


def _shift_y(T: Tensor, dy: Tensor) -> Tensor:
    """Link transforms (T, L, 4, 4) of the same pose moved up by dy (T,)."""
    out = T.clone()
    out[:, :, 1, 3] = out[:, :, 1, 3] + dy[:, None].to(T.dtype)
    return out


_FOOT_LINKS = ("right_ankle", "left_ankle")


def _plant_pass(
    clip: Clip,
    fk,
    T0: Tensor,
    contact: Tensor,
    weight: Tensor,
    ramp: int,
    flat_deg: tuple[float, float],
    max_root_drop: Tensor,
    max_settle: Tensor,
) -> tuple[Clip, Tensor, Tensor, Tensor, Tensor]:
    """One IK pass of :func:`plant_feet` from the pose's float64 link transforms T0 (the root
    drop bounds are (T,) what is left of them after earlier passes).

    Returns the new clip, its link transforms, the root drop (T,), lift (T,) and IK miss (T, 2).
    """
    from egogeom.synth.humanoid import LINK_NAMES, _primitive_lowest, _quat_to_matrix

    f64 = torch.float64
    L = {n: LINK_NAMES.index(n) for n in LINK_NAMES}
    ank = [L["right_ankle"], L["left_ankle"]]
    hips = [L["right_hip"], L["left_hip"]]
    knees = [L["right_knee"], L["left_knee"]]
    corners = _foot_corners(fk)
    R_f = T0[:, ank, :3, :3]  # (T, 2, 3, 3)
    p_a = T0[:, ank, :3, 3]  # (T, 2, 3)

    # the foot rotation wanted: a nearly flat sole turned flat (its up rotated onto world up)
    up_f = R_f[..., :, 1]
    cos_t = up_f[..., 1].clamp(-1.0, 1.0)
    lo, hi = flat_deg
    w_flat = weight * (
        1.0 - _smoothstep((torch.rad2deg(torch.acos(cos_t)) - lo) / max(hi - lo, 1e-6))
    )
    axis = torch.cross(up_f, torch.tensor([0.0, 1.0, 0.0], dtype=f64).expand_as(up_f), dim=-1)
    sin_t = axis.norm(dim=-1, keepdim=True)
    axis = axis / torch.where(sin_t > 1e-12, sin_t, torch.ones_like(sin_t))
    R_t = (
        _quat_to_matrix(quat_from_axis_angle(axis, w_flat * torch.atan2(sin_t[..., 0], cos_t)))
        @ R_f
    )

    # vertical move that puts the (turned) foot box's lowest corner on the floor; in contact
    # exactly that, around contacts the contact's move fading out, never below the floor
    rel_low = (corners[None] @ R_t.transpose(-1, -2))[..., 1].min(dim=-1).values  # (T, 2)
    full = -(p_a[..., 1] + rel_low)
    _, dy = _ramped(contact, full, ramp)
    dy = torch.where(contact, full, torch.maximum(dy, full))
    target = p_a.clone()
    target[..., 1] = target[..., 1] + dy

    # a knee resting on the floor (crawling, kneeling) stays put: the shin turns about the knee
    # hinge instead, so the ankle moves on its circle around the knee to the wanted height
    lows = _primitive_lowest(T0, fk._prims, 1)
    li = fk._prims["link_index"].tolist()
    knee_low = torch.stack(
        [
            lows[:, [i for i, x in enumerate(li) if x in (hips[k], knees[k])]].min(dim=-1).values
            for k in range(2)
        ],
        dim=-1,
    )  # (T, 2) lowest point of thigh and shin
    K = T0[:, knees, :3, 3]
    r0 = p_a - K
    zr = torch.cross(T0[:, knees, :3, 2], r0, dim=-1)
    pc, qc = r0[..., 1], zr[..., 1]
    rho = torch.sqrt(pc * pc + qc * qc)
    ratio = (target[..., 1] - K[..., 1]) / torch.where(rho > 1e-9, rho, torch.ones_like(rho))
    beta = torch.atan2(qc, pc)
    alpha = torch.acos(ratio.clamp(-1.0, 1.0))
    wrap = lambda a: torch.atan2(torch.sin(a), torch.cos(a))  # noqa: E731
    phi1, phi2 = wrap(beta + alpha), wrap(beta - alpha)
    phi = torch.where(phi1.abs() <= phi2.abs(), phi1, phi2)[..., None]
    on_knee = K + r0 * torch.cos(phi) + zr * torch.sin(phi)
    kneeling = 1.0 - _smoothstep((knee_low - 0.02) / 0.06)
    w_knee = torch.where((rho > 1e-3) & (ratio.abs() <= 1.0), kneeling, torch.zeros_like(rho))
    target = target + w_knee[..., None] * (on_knee - target)

    # lower the root where a planted foot is beyond its leg's reach (a sphere about the hip)
    reach = 0.9995 * torch.tensor(
        [
            float(np.linalg.norm(fk.model.joint(f"{s}_knee").origin))
            + float(np.linalg.norm(fk.model.joint(f"{s}_ankle").origin))
            for s in ("right", "left")
        ],
        dtype=f64,
    )  # in the soft IK's zone, where a foot falls short by < 0.5 mm
    v = target - T0[:, hips, :3, 3]
    need = (
        -v[..., 1] - torch.sqrt((reach**2 - v[..., 0] ** 2 - v[..., 2] ** 2).clamp_min(0.0))
    ).clamp_min(0.0)
    need = torch.where(weight > 0, need, torch.zeros_like(need)).max(dim=-1).values
    rest = [i for i, x in enumerate(fk._prims["names"]) if x not in _FOOT_LINKS]
    clear = lows[:, rest].min(dim=-1).values.clamp_min(0.0)  # the drop must not sink the body
    cap = torch.minimum(clear, max_root_drop)
    drop = torch.minimum(_cover(torch.minimum(need, cap), ramp), cap)
    # settle: where even the lowest planted foot floats (grounding pinned a one-frame dip of
    # the mocap, say), the whole body goes down by that much, interpolated across flight
    floating = torch.where(contact, -full, torch.full_like(full, math.inf)).min(dim=-1).values
    on = contact.any(dim=-1)
    floating = torch.where(on, torch.minimum(floating, torch.minimum(clear, max_settle)), 0.0)
    settle = _interp_gaps(on, floating, int(round(0.6 * clip.fps)), ramp)
    settle = torch.minimum(_gauss_smooth(settle.clamp_min(0.0), ramp / 2), max_settle)
    drop = torch.minimum(torch.maximum(drop, settle), clear)
    # a foot off the floor goes down with the root (no IK), unless that would sink it
    rigid = p_a.clone()
    rigid[..., 1] = rigid[..., 1] - drop[:, None]
    target[..., 1] = torch.maximum(
        target[..., 1] - (1.0 - weight) * drop[:, None], p_a[..., 1] + full
    )
    pos = clip.root_pos.clone()
    pos[:, 1] = pos[:, 1] - drop.to(pos.dtype)
    moved = replace(clip, root_pos=pos)

    jr, _ = fk.legs_ik(moved, target, R_t, T_world_link=_shift_y(T0, -drop))
    # (a hyperextended knee is always solved: IK bends knees forward, and so the knee moves
    # continuously, in proportion to its hyperextension, as the leg becomes active)
    knee_j = [JOINT_NAMES.index("right_knee"), JOINT_NAMES.index("left_knee")]
    hyper = 2.0 * torch.atan2(clip.joint_rot[:, knee_j, 3], clip.joint_rot[:, knee_j, 0]) > 0
    active = ((target - rigid).abs().amax(dim=-1) > 1e-9) | (w_flat > 0) | hyper  # (T, 2)
    out = clip.joint_rot.clone()
    for k, side in enumerate(("right", "left")):
        ji = [JOINT_NAMES.index(f"{side}_{j}") for j in ("hip", "knee", "ankle")]
        out[:, ji] = torch.where(active[:, k, None, None], jr[:, ji], clip.joint_rot[:, ji])
    moved = replace(moved, joint_rot=out)

    # whatever the new pose put below the floor (a kneeling shin turning) raises the root again
    T2 = fk.link_transforms(moved).to(f64)
    miss = torch.where(active, (T2[:, ank, :3, 3] - target).norm(dim=-1), torch.zeros_like(dy))
    lift = _cover((-fk.lowest_point(T2).to(f64)).clamp_min(0.0), ramp)
    pos = moved.root_pos.clone()
    pos[:, 1] = pos[:, 1] + lift.to(pos.dtype)
    return replace(moved, root_pos=pos), _shift_y(T2, lift), drop, lift, miss


def plant_feet(
    clip: Clip,
    fk,
    *,
    ramp_seconds: float = 0.2,
    flat_deg: tuple[float, float] = (4.0, 12.0),
    max_root_drop: float = 0.04,
    max_settle: float = 0.1,
    passes: int = 2,
    contact_kwargs: dict | None = None,
) -> tuple[Clip, FootPlant]:
    """Puts every planted foot of a grounded ``clip`` on the floor with leg IK.

    Contacts come from :func:`foot_contacts` (``contact_kwargs``) on each foot box's lowest
    point: its height, and the smallest of the ankle's speeds over the frame before and the
    frame after and that point's speed. In contact a
    foot's box is moved vertically so that its lowest corner is at y = 0 (lifted if it
    penetrates, lowered if it floats); a sole within ``flat_deg[0]`` degrees of flat is turned
    flat on the floor, one tilted more than ``flat_deg[1]`` (heel strike, toe-off, a foot on
    its side) keeps its tilt, smoothly in between. Around each contact the move fades out over
    ``ramp_seconds``, never pushing a foot below the floor. A knee resting on the floor stays
    there: the shin turns about it instead. The legs reach the new foot poses by analytic
    two-bone IK (:meth:`~egogeom.synth.humanoid.HumanoidFK.legs_ik`: hip and knee angles with
    the swivel planes kept, then the ankle for the foot's rotation), so bone lengths stay
    exact. Where a planted foot is beyond its leg's reach the root is lowered, smoothly, by at
    most ``max_root_drop`` metres and never more than the rest of the body's clearance above
    the floor; whatever the new pose puts below the floor raises the root again (``lift``),
    and the pass repeats ``passes`` times with the same contacts so that this lift is
    corrected in turn. ``fk``: a HumanoidFK of the clip's actor. Deterministic.
    """
    if passes < 1:
        raise ValueError(f"passes: expected >= 1, got {passes}")
    f64 = torch.float64
    fps = clip.fps
    from egogeom.synth.humanoid import LINK_NAMES

    ank = [LINK_NAMES.index(n) for n in _FOOT_LINKS]
    T = fk.link_transforms(clip).to(f64)
    corners = _foot_corners(fk)
    world = T[:, ank, None, :3, :3] @ corners[None, :, :, :, None]
    world = world[..., 0] + T[:, ank, None, :3, 3]  # (T, 2, 8, 3)
    height, low_i = world[..., 1].min(dim=-1)

    def vel(x: Tensor) -> Tensor:  # central differences in time, one-sided at the ends
        if x.shape[0] < 2:
            return torch.zeros_like(x)
        v = torch.empty_like(x)
        v[1:-1] = (x[2:] - x[:-2]) * (0.5 * fps)
        v[0] = (x[1] - x[0]) * fps
        v[-1] = (x[-1] - x[-2]) * fps
        return v

    v_low = vel(world).norm(dim=-1).gather(-1, low_i[..., None])[..., 0]
    # the ankle's speed over the step before and the step after (a foot that stops for one
    # frame counts), and its lowest corner's (a foot rolling over its heel or toes)
    p = T[:, ank, :3, 3]
    step = (p[1:] - p[:-1]).norm(dim=-1) * fps
    if p.shape[0] > 1:
        v_ank = torch.minimum(torch.cat([step[:1], step]), torch.cat([step, step[-1:]]))
    else:
        v_ank = torch.zeros_like(height)
    speed = torch.minimum(v_ank, v_low)
    contact = foot_contacts(height, speed, fps, **(contact_kwargs or {}))
    ramp = max(1, int(round(ramp_seconds * fps)))
    weight, _ = _ramped(contact, torch.zeros_like(height), ramp)
    drop = torch.zeros_like(height[:, 0])
    lift = torch.zeros_like(drop)
    for _ in range(passes):
        left = (max_root_drop - drop).clamp_min(0.0), (max_settle - drop).clamp_min(0.0)
        clip, T, d, up, miss = _plant_pass(clip, fk, T, contact, weight, ramp, flat_deg, *left)
        drop, lift = drop + d, lift + up
    dt = clip.root_pos.dtype
    return clip, FootPlant(
        contacts=contact,
        weight=weight.to(dt),
        root_drop=drop.to(dt),
        lift=lift.to(dt),
        miss=miss.to(dt),
    )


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
        swing = _smoothstep((heights[:, k] - 0.05) / 0.1)
        swing = -torch.nn.functional.max_pool1d(
            -torch.cat([swing[:1].expand(6), swing, swing[-1:].expand(6)])[None, None], 13, 1
        )[0, 0]
        for j in ("hip", "knee", "ankle"):
            w[:, JOINT_NAMES.index(f"{side}_{j}")] = _gauss_smooth(swing, 2.0)
    return w


def _still_foot(clip: Clip, fk) -> Tensor:
    """(T, 3) per frame the ankle of the foot that moves least (the stance foot while walking)."""
    from egogeom.synth.humanoid import LINK_NAMES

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

    ``clips``: clip names played in order (default: one clip drawn from :data:`CLIP_NAMES`);
    when ``seconds`` is given, the list is cycled (looping clips repeat) until the motion is
    that long, then cut. Each clip is time-warped (speed uniform in ``speed_range`` with a
    smooth wobble), mirrored with ``mirror_prob``; the whole motion is scaled to the actor's leg
    length, turned to a random heading, moved by up to ``translate_range`` metres on the floor,
    given head motion (:func:`add_head_motion`) and grounded (:func:`ground`) with the actor's
    body. Where the head pose would bring a point ``camera_clearance`` metres in front of the
    head sphere (where a headset camera sits) inside the body, the added rotation is damped
    there (smoothly, toward the clip's own neck pose) and, if that is not enough, the head is
    lifted (pitched up by up to 45 degrees; without ``head_motion`` only this);
    ``camera_points`` (K, 3): the cameras' centres in the head frame to check instead of that
    point (see :func:`head_clearance`). ``upper``: a clip whose spine, head and arms replace
    the motion's (:func:`splice`; time-warped and mirrored like the others); ``perturb_deg``:
    std of smooth per-joint angle changes (:func:`perturb_joints`, 0: none); ``turn_deg``: std
    (degrees per second) of a smooth change of heading along the action (:func:`curve_path`,
    0: none). With ``plant``
    (default) every planted foot is then put on the floor by leg IK (:func:`plant_feet`).
    Deterministic for a given ``rng`` seed/state. ``head_angles`` of the result holds the added
    angles after damping and lifting,
    ``contacts`` the (T, 2) right/left foot contacts (None without ``plant``).
    """
    from egogeom.synth.humanoid import HumanoidFK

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
    gain_t = torch.minimum(_gauss_smooth(gain_t, 0.1 * fps), gain_t)
    lift_t = torch.maximum(_gauss_smooth(lift_t, 0.1 * fps), lift_t)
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
