"""FRAME-69 / Mo2Cap2 joints of the DeepMimic humanoid.

Each FRAME-69 joint the humanoid has an equivalent for is a point fixed in one link, at an
offset derived from the actor's own :class:`~egogeom.synth.humanoid.HumanoidModel` (so joints
scale with the body and bone lengths are constant per actor):

* joints at a URDF joint origin: Hips (root), Spine1 (chest joint), Neck (neck joint = base of
  the neck), LeftArm/RightArm (shoulder), ...ForeArm (elbow), ...Hand (wrist), ...UpLeg (hip),
  ...Leg (knee), ...Foot (ankle);
* interpolated along the spine: Spine (half way root -> chest), Spine2..Spine4 (1/4, 1/2, 3/4
  of chest -> neck); LeftShoulder/RightShoulder (clavicle base, on the chest link);
* on the head sphere: Head (half a radius below its centre: the skull base), Head_end (its
  top);
* on the foot box: ToeBase (ball of the foot, 55 % of the half length ahead of the box centre,
  near the sole), ToeBase_end (the box's front edge, near the sole).

The humanoid has no fingers: the 40 finger joints and the two ``Hand_end`` joints are placed at
their wrist and their mask is False. Every one of the 15 Mo2Cap2 joints is filled.
"""

from __future__ import annotations

import functools

import torch
from torch import Tensor

from egogeom.skeleton import FRAME69, MO2CAP2
from egogeom.synth.humanoid import LINK_NAMES, HumanoidModel, humanoid_model

__all__ = ["joint_table", "frame69_joints", "mo2cap2_joints", "FILLED_JOINTS"]


def _add(a: tuple[float, ...], b: tuple[float, ...], s: float = 1.0) -> tuple[float, float, float]:
    return (a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2])


def _scaled(a: tuple[float, ...], s: float) -> tuple[float, float, float]:
    return (a[0] * s, a[1] * s, a[2] * s)


@functools.lru_cache(maxsize=256)
def joint_table(
    model: HumanoidModel | None = None,
) -> dict[str, tuple[str, tuple[float, float, float]]]:
    """Filled FRAME-69 joint name -> (link, offset in that link's frame, metres)."""
    m = model or humanoid_model()
    o = (0.0, 0.0, 0.0)
    table: dict[str, tuple[str, tuple[float, float, float]]] = {
        "Hips": ("root", o),
        "Spine": ("root", _scaled(m.joint("chest").origin, 0.5)),
        "Spine1": ("chest", o),
        "Spine2": ("chest", _scaled(m.joint("neck").origin, 0.25)),
        "Spine3": ("chest", _scaled(m.joint("neck").origin, 0.5)),
        "Spine4": ("chest", _scaled(m.joint("neck").origin, 0.75)),
        "Neck": ("neck", o),
    }
    c, r = m.head_centre, m.head_radius
    table["Head"] = ("neck", _add(c, (0.0, -0.5 * r, 0.0)))
    table["Head_end"] = ("neck", _add(c, (0.0, r, 0.0)))
    for side, sign in (("Left", "left"), ("Right", "right")):
        sh = m.joint(f"{sign}_shoulder").origin
        table[f"{side}Shoulder"] = ("chest", (0.5 * sh[0], 0.95 * sh[1], 0.3 * sh[2]))
        table[f"{side}Arm"] = (f"{sign}_shoulder", o)
        table[f"{side}ForeArm"] = (f"{sign}_elbow", o)
        table[f"{side}Hand"] = (f"{sign}_wrist", o)
        table[f"{side}UpLeg"] = (f"{sign}_hip", o)
        table[f"{side}Leg"] = (f"{sign}_knee", o)
        table[f"{side}Foot"] = (f"{sign}_ankle", o)
        foot = m.primitive(f"{sign}_ankle")
        fc, fh = foot.centre, foot.half_extents
        sole = fc[1] - fh[1]
        table[f"{side}ToeBase"] = (
            f"{sign}_ankle",
            (fc[0] + 0.55 * fh[0], sole + 0.4 * fh[1], fc[2]),
        )
        table[f"{side}ToeBase_end"] = (f"{sign}_ankle", (fc[0] + fh[0], sole + 0.4 * fh[1], fc[2]))
    return table


#: Names of the FRAME-69 joints this module fills (the others are fingers).
FILLED_JOINTS: tuple[str, ...] = tuple(n for n in FRAME69.names if n in joint_table())


@functools.lru_cache(maxsize=256)
def _gather(model: HumanoidModel) -> tuple[list[int], list[tuple[float, float, float]], list[bool]]:
    table = joint_table(model)
    links, offsets, mask = [], [], []
    for name in FRAME69.names:
        if name in table:
            link, off = table[name]
            filled = True
        else:  # a finger: at its wrist, not filled
            link, off, filled = (
                ("left_wrist" if name.startswith("Left") else "right_wrist"),
                (0.0, 0.0, 0.0),
                False,
            )
        links.append(LINK_NAMES.index(link))
        offsets.append(off)
        mask.append(filled)
    return links, offsets, mask


def frame69_joints(
    T_world_link: Tensor, model: HumanoidModel | None = None
) -> tuple[Tensor, Tensor]:
    """FRAME-69 joints from link transforms.

    T_world_link: (..., L, 4, 4) for :data:`~egogeom.synth.humanoid.LINK_NAMES` ->
    joints (..., 69, 3) in :data:`egogeom.skeleton.FRAME69` order and mask (69,) bool.
    """
    model = model or humanoid_model()
    if T_world_link.shape[-3:] != (len(LINK_NAMES), 4, 4):
        raise ValueError(
            f"T_world_link: expected shape (..., {len(LINK_NAMES)}, 4, 4), "
            f"got {tuple(T_world_link.shape)}"
        )
    links, offsets, mask = _gather(model)
    idx = torch.tensor(links, device=T_world_link.device)
    off = torch.tensor(offsets, dtype=T_world_link.dtype, device=T_world_link.device)
    T = T_world_link[..., idx, :, :]  # (..., 69, 4, 4)
    joints = (T[..., :3, :3] @ off[..., None])[..., 0] + T[..., :3, 3]
    return joints, torch.tensor(mask, device=T_world_link.device)


def mo2cap2_joints(T_world_link: Tensor, model: HumanoidModel | None = None) -> Tensor:
    """The 15 Mo2Cap2 joints in FRAME order: (..., L, 4, 4) -> (..., 15, 3)."""
    joints, _ = frame69_joints(T_world_link, model)
    return joints[..., list(FRAME69.indices(MO2CAP2.names)), :]
