"""Natural head motion relative to the torso, through the neck joint, and the headset's room.

:func:`add_head_motion` draws smooth pitch, yaw and roll; :func:`apply_head_angles` adds them to
a clip's own neck angles (decomposed as ``Ry(yaw) Rz(pitch) Rx(roll)`` in the chest frame) within
:data:`HEAD_LIMITS_DEG`; :func:`head_clearance` measures how close a head-mounted camera comes to
the rest of the body.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import torch
from torch import Tensor

from egogeom import se3
from egogeom.synth.body import _tensors, primitive_signed_distance
from egogeom.synth.clips import Clip, make_continuous
from egogeom.synth.humanoid import JOINT_NAMES
from egogeom.synth.signals import smooth_noise, soft_clip

__all__ = ["HEAD_LIMITS_DEG", "add_head_motion", "apply_head_angles", "head_clearance"]

NECK = JOINT_NAMES.index("neck")

#: Limits (degrees) of the head relative to the torso at the neck: pitch (about +z, positive
#: looks up), yaw (about +y, positive turns left), roll (about +x). Flexion 60, extension 50,
#: rotation 70, lateral bend 35: inside the adult range of motion, away from its ends.
HEAD_LIMITS_DEG = {"pitch": (-60.0, 50.0), "yaw": (-70.0, 70.0), "roll": (-35.0, 35.0)}


def _euler_yzx(q: Tensor) -> Tensor:
    """(..., 4) -> (..., 3) (yaw a, pitch b, roll c) with R = Ry(a) Rz(b) Rx(c)."""
    r = se3.quaternion_to_matrix(q.double())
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
    return se3.quaternion_multiply(
        se3.quaternion_multiply(se3.quaternion_about_axis(ey, a), se3.quaternion_about_axis(ez, b)),
        se3.quaternion_about_axis(ex, c),
    )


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
            soft_clip(own[:, 0] + added[:, 1], *lim["yaw"], soft),
            soft_clip(own[:, 1] + added[:, 0], *lim["pitch"], soft),
            soft_clip(own[:, 2] + added[:, 2], *lim["roll"], soft),
        ],
        dim=-1,
    )
    q = _quat_yzx(total).to(clip.joint_rot.dtype)
    jr = clip.joint_rot.clone()
    jr[:, NECK] = make_continuous(q)
    return replace(clip, joint_rot=jr)


def head_clearance(clip: Clip, fk, offset: float = 0.0, points: Tensor | None = None) -> Tensor:
    """(T,) exact distance from the point ``offset`` m in front of the head sphere to the rest of
    the body (every shape but the head), from :class:`~egogeom.synth.kinematics.HumanoidFK` ``fk``.

    ``points`` (K, 3): instead, points fixed in the head frame (axes of the ``neck`` link, origin
    at the head centre; e.g. a headset's camera centres): the least distance of any of them.
    """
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
