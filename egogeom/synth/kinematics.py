"""Batched forward kinematics of one actor's humanoid, and analytic leg IK.

:class:`HumanoidFK` composes the link transforms straight from a clip's quaternions down the
fixed 15-link tree (the pytorch-kinematics chain of the converted URDF,
:func:`~egogeom.synth.humanoid.humanoid_urdf`, is its tested reference), and from them the FRAME-69
joints (:mod:`egogeom.synth.joints`), the head pose and the body's lowest points;
:meth:`HumanoidFK.legs_ik` puts the ankles on targets with :func:`two_bone_ik`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor

from egogeom import se3
from egogeom.synth.actor import Actor
from egogeom.synth.extra import require
from egogeom.synth.humanoid import (
    HINGE_JOINTS,
    JOINT_NAMES,
    LINK_NAMES,
    SPHERICAL_JOINTS,
    HumanoidModel,
    humanoid_model,
    humanoid_urdf,
)
from egogeom.synth.joints import frame69_joints
from egogeom.synth.urdf import quat_to_euler_xyz

__all__ = ["two_bone_ik", "PoseSequence", "HeadPose", "HumanoidFK"]


_HINGE_INDEX = [i for i, j in enumerate(JOINT_NAMES) if j in HINGE_JOINTS]


def _matrix_to_quat(R: Tensor) -> Tensor:
    """(..., 3, 3) rotation -> (..., 4) w, x, y, z with w >= 0 (Shepperd: largest pivot).

    Not :func:`egogeom.se3.matrix_to_quaternion` (kornia's branches and scaling): the two agree
    to rounding but not bit for bit, and the IK's joint rotations feed the stored joints, poses
    and images of the synthetic data.
    """
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    # four candidate (unnormalised) quaternions, each well conditioned where its pivot is large
    cands = torch.stack(
        [
            torch.stack(
                [
                    1 + tr,
                    R[..., 2, 1] - R[..., 1, 2],
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 1, 0] - R[..., 0, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    R[..., 2, 1] - R[..., 1, 2],
                    1 + m00 - m11 - m22,
                    R[..., 0, 1] + R[..., 1, 0],
                    R[..., 0, 2] + R[..., 2, 0],
                ],
                -1,
            ),
            torch.stack(
                [
                    R[..., 0, 2] - R[..., 2, 0],
                    R[..., 0, 1] + R[..., 1, 0],
                    1 - m00 + m11 - m22,
                    R[..., 1, 2] + R[..., 2, 1],
                ],
                -1,
            ),
            torch.stack(
                [
                    R[..., 1, 0] - R[..., 0, 1],
                    R[..., 0, 2] + R[..., 2, 0],
                    R[..., 1, 2] + R[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                -1,
            ),
        ],
        -2,
    )  # (..., 4, 4)
    pivot = torch.stack([tr, m00, m11, m22], -1).argmax(-1)
    q = torch.gather(cands, -2, pivot[..., None, None].expand(*pivot.shape, 1, 4))[..., 0, :]
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.where(q[..., :1] < 0, -q, q)


def _unit(v: Tensor, eps: float = 1e-12) -> Tensor:
    n = v.norm(dim=-1, keepdim=True)
    return v / torch.where(n > eps, n, torch.ones_like(n))


def two_bone_ik(
    root: Tensor,
    axis: Tensor,
    target: Tensor,
    upper: float | Tensor,
    lower: float | Tensor,
    bend: float | Tensor = -1.0,
    softness: float = 0.002,
) -> tuple[Tensor, Tensor, Tensor]:
    """Analytic two-bone IK in the form :class:`HumanoidFK` uses for a leg (or an arm).

    The upper link sits at ``root``; its bone runs ``upper`` metres along its own -y to a hinge
    about its own +z (the knee), whose link's bone runs ``lower`` metres along -y to the end
    (the ankle). Solves for the upper link's world rotation and the hinge angle that put the
    end on ``target``, keeping the hinge axis (the swivel plane's normal) as close as possible
    to ``axis``: the new axis is ``axis`` minus its component along root -> target.

    root, axis, target: (..., 3) world (``axis`` need not be unit); upper, lower: bone lengths;
    bend: sign of the hinge angle, (...) or a float (knees bend negative about +z);
    softness: the last ``softness`` fraction of the full reach ``upper + lower`` is soft
    ("soft IK"): a distance d past ``a = (1 - softness) reach`` is solved as
    ``a + softness reach (1 - exp(-(d - a) / (softness reach)))``, so the knee never snaps
    straight (where the swivel plane is undefined and the angle has infinite gain) and the end
    falls short by at most ~0.4 ``softness reach`` while the target is within reach; 0 clamps
    hard at full extension. Distances under ``|upper - lower|`` are clamped up to it.
    Returns ``R_world_upper`` (..., 3, 3), the hinge angle (...) and ``reached`` (...) bool:
    whether the end lands exactly on ``target`` (False in the soft zone or beyond).
    """
    dtype = root.dtype
    L1 = torch.as_tensor(upper, dtype=dtype, device=root.device)
    L2 = torch.as_tensor(lower, dtype=dtype, device=root.device)
    bend = torch.as_tensor(bend, dtype=dtype, device=root.device)
    d = target - root
    dist = d.norm(dim=-1)
    lo = (L1 - L2).abs() * 1.001 + 1e-6
    full = L1 + L2
    a = (1.0 - softness) * full
    if softness > 0:
        over = ((dist - a) / (softness * full)).clamp_min(0.0)
        D = torch.where(dist > a, a + softness * full * (1.0 - torch.exp(-over)), dist)
    else:
        D = dist.clamp(max=full)
    reached = (dist >= lo) & (dist <= a)
    D = D.clamp(min=lo)
    c = ((D * D - L1 * L1 - L2 * L2) / (2 * L1 * L2)).clamp(-1.0, 1.0)
    theta = torch.where(bend > 0, 1.0, -1.0) * torch.acos(c)
    # swivel plane: the given axis with its component along the leg removed
    e1 = _unit(d)
    n = axis - (axis * e1).sum(-1, keepdim=True) * e1
    # degenerate (axis along the leg): any normal; cross with whichever world axis is less parallel
    ex = torch.zeros_like(e1)
    ex[..., 0] = 1.0
    ey = torch.zeros_like(e1)
    ey[..., 1] = 1.0
    alt = torch.where(
        (e1[..., :1].abs() < 0.9), torch.cross(e1, ex, dim=-1), torch.cross(e1, ey, dim=-1)
    )
    n = _unit(torch.where(n.norm(dim=-1, keepdim=True) > 1e-9, n, alt))
    e2 = torch.cross(n, e1, dim=-1)
    E = torch.stack([e1, e2, n], dim=-1)  # columns
    # the same frame in the upper link: end at (L2 sin t, -L1 - L2 cos t, 0), hinge axis +z
    f = torch.stack(
        [L2 * torch.sin(theta), -L1 - L2 * torch.cos(theta), torch.zeros_like(theta)], -1
    )
    f1 = _unit(f)  # (its norm is D up to rounding; normalised so R stays a rotation)
    f3 = torch.zeros_like(f1)
    f3[..., 2] = 1.0
    f2 = torch.cross(f3, f1, dim=-1)
    F = torch.stack([f1, f2, f3], dim=-1)
    return E @ F.transpose(-1, -2), theta, reached


class PoseSequence(Protocol):
    """What FK reads from a :class:`~egogeom.synth.clips.Clip` or
    :class:`~egogeom.synth.motion.Motion`."""

    root_pos: Tensor  # (T, 3) metres, world (y up)
    root_rot: Tensor  # (T, 4) w, x, y, z: T_world_root rotation
    joint_rot: Tensor  # (T, 12, 4) w, x, y, z per JOINT_NAMES: child link relative to parent


@dataclass(frozen=True)
class HeadPose:
    """The head for the rig, per frame.

    ``T_world_head``: (T, 4, 4) frame at the head sphere centre with the ``neck`` link's axes:
    +x where the face looks, +y the top of the head, +z the head's right ear. ``centre``: (T, 3)
    (the translation of ``T_world_head``); ``radius``: the head sphere radius in metres.
    """

    T_world_head: Tensor
    centre: Tensor
    radius: float

    @property
    def forward(self) -> Tensor:
        """(T, 3) unit gaze direction (+x of the head frame)."""
        return self.T_world_head[..., :3, 0]

    @property
    def up(self) -> Tensor:
        """(T, 3) unit direction of the top of the head (+y of the head frame)."""
        return self.T_world_head[..., :3, 1]


class HumanoidFK:
    """Batched forward kinematics of one actor's humanoid.

    ``link_transforms(motion)`` -> (T, L, 4, 4) ``T_world_link`` for
    :data:`~egogeom.synth.humanoid.LINK_NAMES`; ``joints(motion)`` -> (T, 69, 3) FRAME-69 joints and
    their (69,) filled mask; ``head(motion)`` -> :class:`HeadPose`; ``lowest_point(motion)`` -> (T,)
    height of the lowest point of the body geometry.

    The transforms are composed directly from the clip's quaternions down the (fixed, 15-link) tree:
    ``T_child = T_parent @ [R(q) | origin]`` for spherical joints, the twist about +z of the stored
    quaternion for hinges, the identity for fixed joints; a few batched matrix products per link
    instead of an URDF chain. :attr:`chain` (built on first use) is the same body as a
    pytorch-kinematics chain of the converted URDF (:func:`~egogeom.synth.humanoid.humanoid_urdf`):
    the reference this FK is tested against.
    """

    def __init__(
        self,
        actor: Actor | None = None,
        *,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> None:
        self.actor = actor or Actor()
        self.model = humanoid_model(self.actor)
        self.dtype = dtype
        self.device = torch.device(device)
        self._chain: Any = None
        self._perm: Tensor | None = None
        self._prims = _primitive_tensors(self.model, dtype, self.device)
        # the tree in LINK_NAMES order: parent link index, joint origin, clip joint index
        spec = {j.child: j for j in self.model.joints}
        self._tree: list[tuple[int, int, str]] = []  # (parent link, clip joint or -1, kind)
        origins = []
        for name in LINK_NAMES[1:]:
            j = spec[name]
            kind = j.kind if j.kind != "revolute" else "hinge"
            clip_j = JOINT_NAMES.index(j.name) if j.name in JOINT_NAMES else -1
            self._tree.append((LINK_NAMES.index(j.parent), clip_j, kind))
            origins.append(j.origin)
        self._origins = torch.tensor(origins, dtype=dtype, device=self.device)  # (L - 1, 3)
        # per link its origin as a (3, 1) column, made once (link_transforms runs ~10 times
        # per motion draw, on a few frames: the per-call tensor indexing showed in profiles)
        self._origin_cols = list(self._origins[:, :, None].unbind(0))

    @property
    def chain(self) -> Any:
        """The pytorch-kinematics chain of :func:`~egogeom.synth.humanoid.humanoid_urdf` (built on
        first use)."""
        if self._chain is None:
            pk = require("pytorch_kinematics")
            self._chain = pk.build_chain_from_urdf(humanoid_urdf(self.model)).to(
                dtype=self.dtype, device=self.device
            )
            names = self._chain.get_joint_parameter_names()
            # column of the FK input for each (clip joint, euler axis) pair
            cols: list[int] = []
            for j in JOINT_NAMES:
                if j in SPHERICAL_JOINTS:
                    cols.extend(names.index(f"{j}_{a}") for a in "xyz")
                else:
                    cols.append(names.index(j))
            if len(cols) != len(names) or sorted(cols) != list(range(len(names))):
                raise RuntimeError("humanoid URDF conversion lost a joint")  # pragma: no cover
            self._perm = torch.tensor(np.argsort(cols), device=self.device)
        return self._chain

    # -- angles -----------------------------------------------------------------------------

    def joint_angles(self, motion: PoseSequence) -> Tensor:
        """(T, D) pytorch-kinematics joint values (:attr:`chain` order) from the quaternions."""
        self.chain  # noqa: B018 - builds the chain and the column permutation
        assert self._perm is not None
        q = motion.joint_rot.to(device=self.device)
        parts = []
        for i, j in enumerate(JOINT_NAMES):
            if j in SPHERICAL_JOINTS:
                parts.append(quat_to_euler_xyz(q[:, i]))
            else:
                parts.append(se3.quaternion_twist_angle(q[:, i], 2)[:, None])
        flat = torch.cat(parts, dim=-1)  # clip order
        return flat[:, self._perm].to(self.dtype)

    # -- transforms ---------------------------------------------------------------------------

    def link_transforms(self, motion: PoseSequence) -> Tensor:
        """(T, L, 4, 4) ``T_world_link`` of :data:`~egogeom.synth.humanoid.LINK_NAMES` (link
        frames, not mass centres)."""
        root_pos = motion.root_pos.to(device=self.device, dtype=self.dtype)
        if root_pos.ndim != 2 or root_pos.shape[-1] != 3:
            raise ValueError(f"motion.root_pos: expected shape (T, 3), got {tuple(root_pos.shape)}")
        n = root_pos.shape[0]
        q = motion.joint_rot.to(device=self.device, dtype=self.dtype)
        # hinges: the twist about +z of the stored quaternion (what the URDF's revolute joint
        # about +z turns by); spherical joints: the whole rotation
        q = q.clone()
        q[:, _HINGE_INDEX, 1:3] = 0.0
        R_joint = se3.quaternion_to_matrix(q).unbind(1)  # 12 x (T, 3, 3), normalised there
        R = [se3.quaternion_to_matrix(motion.root_rot.to(device=self.device, dtype=self.dtype))]
        p = [root_pos]
        for (parent, clip_j, kind), origin in zip(self._tree, self._origin_cols, strict=True):
            Rp, pp = R[parent], p[parent]
            p.append(pp + (Rp @ origin)[..., 0])
            R.append(Rp if kind == "fixed" else Rp @ R_joint[clip_j])
        out = torch.zeros(n, len(LINK_NAMES), 4, 4, dtype=self.dtype, device=self.device)
        out[:, :, :3, :3] = torch.stack(R, dim=1)
        out[:, :, :3, 3] = torch.stack(p, dim=1)
        out[:, :, 3, 3] = 1.0
        return out

    def link_transforms_chain(self, motion: PoseSequence) -> Tensor:
        """:meth:`link_transforms` through the pytorch-kinematics :attr:`chain` (the reference:
        Euler angles of the quaternions into the converted URDF)."""
        root_pos = motion.root_pos.to(device=self.device, dtype=self.dtype)
        th = self.joint_angles(motion)
        T_base_link = self.chain.forward_kinematics_tensor(th)[
            self.chain.get_frame_indices(*LINK_NAMES)
        ].transpose(0, 1)  # (T, L, 4, 4)
        T_world_base = torch.zeros(root_pos.shape[0], 4, 4, dtype=self.dtype, device=self.device)
        T_world_base[:, :3, :3] = se3.quaternion_to_matrix(
            motion.root_rot.to(device=self.device, dtype=self.dtype)
        )
        T_world_base[:, :3, 3] = root_pos
        T_world_base[:, 3, 3] = 1.0
        return T_world_base[:, None] @ T_base_link

    def link_points(
        self, T_world_link: Tensor, link: str, offset: Tensor | tuple[float, float, float]
    ) -> Tensor:
        """(T, 3) world position of a point fixed in ``link`` at ``offset`` (metres, link frame)."""
        i = LINK_NAMES.index(link)
        off = torch.as_tensor(offset, dtype=T_world_link.dtype, device=T_world_link.device)
        return (T_world_link[:, i, :3, :3] @ off[:, None])[..., 0] + T_world_link[:, i, :3, 3]

    def joints(
        self, motion: PoseSequence, T_world_link: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """FRAME-69 joints: (T, 69, 3) world positions and a (69,) bool mask of filled joints.

        Joints the humanoid has no equivalent for (fingers) sit at their hand with mask False.
        """
        if T_world_link is None:
            T_world_link = self.link_transforms(motion)
        return frame69_joints(T_world_link, self.model)

    def head(self, motion: PoseSequence, T_world_link: Tensor | None = None) -> HeadPose:
        """Head sphere centre/radius and ``T_world_head`` (axes of the ``neck`` link) per frame."""
        if T_world_link is None:
            T_world_link = self.link_transforms(motion)
        T_neck = T_world_link[:, LINK_NAMES.index("neck")]
        c = torch.tensor(self.model.head_centre, dtype=T_neck.dtype, device=T_neck.device)
        T = T_neck.clone()
        T[:, :3, 3] = (T_neck[:, :3, :3] @ c[:, None])[..., 0] + T_neck[:, :3, 3]
        return HeadPose(T_world_head=T, centre=T[:, :3, 3], radius=self.model.head_radius)

    def primitive_lowest(self, T_world_link: Tensor, up: int = 1) -> Tensor:
        """(T, P) lowest height (world axis ``up``) of each of ``model.all_primitives``."""
        return _primitive_lowest(T_world_link, self._prims, up)

    def lowest_point(self, T_world_link: Tensor, up: int = 1) -> Tensor:
        """(T,) smallest height (world axis ``up``) of any collision primitive, exactly."""
        return _lowest_point(T_world_link, self._prims, up)

    def foot_heights(self, T_world_link: Tensor, up: int = 1) -> Tensor:
        """(T, 2) lowest height of the right and left foot boxes."""
        low = _primitive_lowest(T_world_link, self._prims, up)
        idx = [self._prims["names"].index(n) for n in ("right_ankle", "left_ankle")]
        return low[:, idx]

    def legs_ik(
        self,
        motion: PoseSequence,
        targets: Tensor,
        foot_rotation: Tensor | None = None,
        *,
        T_world_link: Tensor | None = None,
        softness: float = 0.002,
        bend: float | Tensor | None = -1.0,
    ) -> tuple[Tensor, Tensor]:
        """Two-bone IK of both legs: joint rotations that put each ankle on its target.

        targets: (T, 2, 3) world ankle positions, right then left leg; foot_rotation: optional
        (T, 2, 3, 3) world rotations wanted for the ankle links (default: kept as they are).
        Each hip (spherical) and knee (hinge about +z) comes from :func:`two_bone_ik` with the
        knee's swivel plane kept closest to the current one and the knee angle's sign ``bend``
        (default -1: knees bend forward; a (T, 2) tensor per frame and leg; None: the sign of
        the current knee angle, which flips the knee where a clip hyperextends it);
        each ankle then turns so that its foot gets ``foot_rotation``. Bone lengths are the
        model's (FK consumes only rotations), root and all other joints are unchanged.
        Returns ``joint_rot`` (T, 12, 4) and ``reached`` (T, 2) bool (False where the target
        was in the soft last ``softness`` of the reach or beyond, see :func:`two_bone_ik`: the
        leg then stretches toward it, short by millimetres within reach).
        """
        if T_world_link is None:
            T_world_link = self.link_transforms(motion)
        f64 = torch.float64
        T = T_world_link.to(f64)
        tg = torch.as_tensor(targets).to(device=T.device, dtype=f64)
        if tg.shape != (T.shape[0], 2, 3):
            raise ValueError(f"targets: expected shape ({T.shape[0]}, 2, 3), got {tuple(tg.shape)}")
        jr = motion.joint_rot.to(device=T.device)
        # both legs at once, on a (T, 2) batch: the same element-wise operations and 3x3
        # products as leg by leg, so the same bits, in half the calls
        sides = ("right", "left")
        hip_l = [LINK_NAMES.index(f"{s}_hip") for s in sides]
        ank_l = [LINK_NAMES.index(f"{s}_ankle") for s in sides]
        ji = [[JOINT_NAMES.index(f"{s}_{j}") for j in ("hip", "knee", "ankle")] for s in sides]
        L1, L2 = (
            torch.tensor(
                [float(np.linalg.norm(self.model.joint(f"{s}_{j}").origin)) for s in sides],
                dtype=f64,
                device=T.device,
            )
            for j in ("knee", "ankle")
        )
        if bend is None:
            knee = se3.quaternion_twist_angle(jr[:, [ji[0][1], ji[1][1]]].to(f64), 2)
            sign = torch.where(knee > 0, 1.0, -1.0).to(f64)
        else:
            sign = torch.as_tensor(bend, dtype=f64, device=T.device)
            sign = sign[:, None] if sign.ndim == 1 else sign  # (T,): the same for both legs
        R_hip, theta, reached = two_bone_ik(
            T[:, hip_l, :3, 3], T[:, hip_l, :3, 2], tg, L1, L2, sign, softness
        )  # (T, 2, 3, 3), (T, 2), (T, 2)
        R_foot = T[:, ank_l, :3, :3] if foot_rotation is None else foot_rotation.to(f64)
        R_root = T[:, LINK_NAMES.index("root"), None, :3, :3]
        q_knee = se3.elementary_quaternion(2, theta)
        R_knee = R_hip @ se3.quaternion_to_matrix(q_knee)
        new = torch.stack(
            [
                _matrix_to_quat(R_root.transpose(-1, -2) @ R_hip),
                q_knee,
                _matrix_to_quat(R_knee.transpose(-1, -2) @ R_foot),
            ],
            dim=2,
        ).to(jr.dtype)  # (T, 2, 3, 4)
        out = jr.clone()
        for k in range(2):
            old = jr[:, ji[k]]
            # stay in the hemisphere of the old quaternions (blending and slerp need it)
            out[:, ji[k]] = torch.where(
                (new[:, k] * old).sum(-1, keepdim=True) < 0, -new[:, k], new[:, k]
            )
        return out, reached


def _primitive_tensors(
    model: HumanoidModel, dtype: torch.dtype, device: torch.device
) -> dict[str, Any]:
    prims = model.all_primitives
    return {
        "names": [p.name for p in prims],
        "link_index": torch.tensor([LINK_NAMES.index(p.link) for p in prims], device=device),
        "kind": [p.kind for p in prims],
        "centre": torch.tensor([p.centre for p in prims], dtype=dtype, device=device),
        "rotation": torch.tensor([p.rotation for p in prims], dtype=dtype, device=device),
        "radius": torch.tensor([p.radius for p in prims], dtype=dtype, device=device),
        "half_length": torch.tensor([p.half_length for p in prims], dtype=dtype, device=device),
        "half_extents": torch.tensor([p.half_extents for p in prims], dtype=dtype, device=device),
    }


def _primitive_lowest(T_world_link: Tensor, prims: dict[str, Any], up: int) -> Tensor:
    """(T, P) lowest height of each primitive: sphere c - r, capsule min end - r, box min corner."""
    T = T_world_link[:, prims["link_index"]]  # (T, P, 4, 4)
    R = T[..., :3, :3] @ prims["rotation"].to(T.dtype)  # primitive axes in world
    c = (T[..., :3, :3] @ prims["centre"].to(T.dtype)[..., None])[..., 0] + T[..., :3, 3]
    cu = c[..., up]
    # support of the shape in direction -up: |R^T e_up| weighted by half sizes
    ru = R[..., up, :].abs()  # (T, P, 3): |cos| between each primitive axis and up
    box = (ru * prims["half_extents"].to(T.dtype)).sum(-1)
    cap = ru[..., 2] * prims["half_length"].to(T.dtype) + prims["radius"].to(T.dtype)
    return cu - torch.where(
        prims["half_length"].to(T.dtype) > 0,
        cap,
        torch.where(prims["radius"] > 0, prims["radius"].to(T.dtype), box),
    )


def _lowest_point(T_world_link: Tensor, prims: dict[str, Any], up: int) -> Tensor:
    return _primitive_lowest(T_world_link, prims, up).min(dim=-1).values
