"""Real motion capture for the synthetic data: the DeepMimic clips shipped with pybullet.

A DeepMimic frame holds 44 numbers: its duration, the root position (3, metres, y up, +x
forward), the root quaternion, then chest, neck, right hip (quaternions), right knee (angle),
right ankle, right shoulder (quaternions), right elbow (angle) and the same for the left side;
quaternions are stored w, x, y, z. :func:`load_clip` turns a file into a :class:`Clip` at a
fixed frame rate (slerp), with the four hinge angles stored as quaternions about +z so that
every joint blends, mirrors and resamples the same way; :func:`resample` changes the rate.
Editing clips is :mod:`egogeom.synth.motion_augment`.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor

from egogeom import se3
from egogeom.synth.extra import require
from egogeom.synth.humanoid import JOINT_NAMES

if TYPE_CHECKING:
    from typing import Self

__all__ = [
    "CLIP_NAMES",
    "LOOPING_CLIPS",
    "Clip",
    "clip_path",
    "load_clip",
    "resample",
    "quat_slerp",
    "make_continuous",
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


def quat_slerp(a: Tensor, b: Tensor, t: Tensor) -> Tensor:
    """Shortest-arc spherical interpolation; a, b: (..., 4), t: (...) in [0, 1] -> (..., 4).

    Falls back to normalised lerp when a and b (nearly) coincide, so no division by ~0. Not
    :func:`egogeom.se3.slerp` (an atan2 half angle, another small-angle switch): the two agree to
    rounding but not bit for bit, and every stored byte of the synthetic data descends from this
    arithmetic (the clips are resampled and blended with it).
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
    return se3.normalize_quaternion(wa * a + wb * b)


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


def clip_path(name: str) -> Path:
    """Path of ``pybullet_data/data/motions/humanoid3d_<name>.txt``."""
    if name not in CLIP_NAMES:
        raise ValueError(f"clip name: expected one of {', '.join(CLIP_NAMES)}, got {name!r}")
    pybullet_data = require("pybullet_data")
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


def make_continuous(q: Tensor) -> Tensor:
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
    grid (used by :func:`~egogeom.synth.motion_augment.time_warp`).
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
    c = _resampled_clip(name, float(fps), dtype)
    # every action loads its clips: the resampling is done once per process, and each caller
    # gets its own tensors (callers may write into them)
    return replace(
        c,
        root_pos=c.root_pos.clone(),
        root_rot=c.root_rot.clone(),
        joint_rot=c.joint_rot.clone(),
        segment=c._segment.clone(),
    )


@functools.lru_cache(maxsize=64)
def _resampled_clip(name: str, fps: float, dtype: torch.dtype) -> Clip:
    frames = _read_frames(name)
    times, root_pos, root_rot, joint_rot = _frames_to_arrays(frames)
    times_t = torch.from_numpy(times)
    pos = torch.from_numpy(root_pos.copy())
    rot = make_continuous(se3.normalize_quaternion(torch.from_numpy(root_rot.copy())))
    jr = make_continuous(se3.normalize_quaternion(torch.from_numpy(joint_rot.copy())))
    n = int(math.floor(times[-1] * fps + 1e-6)) + 1
    t = torch.arange(n, dtype=torch.float64) / fps
    p, r, j = _sample(times_t, pos, rot, jr, t)
    return Clip(
        name=name,
        fps=float(fps),
        root_pos=p.to(dtype),
        root_rot=make_continuous(r).to(dtype),
        joint_rot=make_continuous(j).to(dtype),
    )
