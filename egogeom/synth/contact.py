"""The body on the floor: grounding and foot contact.

:func:`ground` shifts a clip vertically so that the body stands on y = 0 (contact frames touch
it, flight frames keep their arc); :func:`foot_contacts` finds planted feet from their height and
speed; :func:`plant_feet` puts each planted foot flat on the floor by two-bone leg IK
(:meth:`~egogeom.synth.kinematics.HumanoidFK.legs_ik`), lowering the root where a foot is out of
reach. ``fk`` arguments are the :class:`~egogeom.synth.kinematics.HumanoidFK` of the clip's actor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import Tensor

from egogeom import se3
from egogeom.synth.clips import Clip
from egogeom.synth.humanoid import JOINT_NAMES, LINK_NAMES
from egogeom.synth.signals import gauss_smooth, smoothstep

__all__ = ["ground_offset", "ground", "foot_contacts", "FootPlant", "plant_feet"]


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
    offset = gauss_smooth(offset, smooth_seconds * fps)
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
    w_p = smoothstep(1.0 - (idx - prev).to(value.dtype) / (ramp + 1))
    w_n = smoothstep(1.0 - (nxt - idx).to(value.dtype) / (ramp + 1))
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
    w_p = smoothstep(1.0 - (idx - prev).to(value.dtype) / (ramp + 1))
    w_n = smoothstep(1.0 - (nxt - idx).to(value.dtype) / (ramp + 1))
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
    return torch.maximum(gauss_smooth(m, half / 3.0), x)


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
        1.0 - smoothstep((torch.rad2deg(torch.acos(cos_t)) - lo) / max(hi - lo, 1e-6))
    )
    axis = torch.cross(up_f, torch.tensor([0.0, 1.0, 0.0], dtype=f64).expand_as(up_f), dim=-1)
    sin_t = axis.norm(dim=-1, keepdim=True)
    axis = axis / torch.where(sin_t > 1e-12, sin_t, torch.ones_like(sin_t))
    R_t = (
        se3.quaternion_to_matrix(
            se3.quaternion_about_axis(axis, w_flat * torch.atan2(sin_t[..., 0], cos_t))
        )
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
    lows = fk.primitive_lowest(T0, 1)
    li = [LINK_NAMES.index(p.link) for p in fk.model.all_primitives]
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
    kneeling = 1.0 - smoothstep((knee_low - 0.02) / 0.06)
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
    rest = [i for i, p in enumerate(fk.model.all_primitives) if p.name not in _FOOT_LINKS]
    clear = lows[:, rest].min(dim=-1).values.clamp_min(0.0)  # the drop must not sink the body
    cap = torch.minimum(clear, max_root_drop)
    drop = torch.minimum(_cover(torch.minimum(need, cap), ramp), cap)
    # settle: where even the lowest planted foot floats (grounding pinned a one-frame dip of
    # the mocap, say), the whole body goes down by that much, interpolated across flight
    floating = torch.where(contact, -full, torch.full_like(full, math.inf)).min(dim=-1).values
    on = contact.any(dim=-1)
    floating = torch.where(on, torch.minimum(floating, torch.minimum(clear, max_settle)), 0.0)
    settle = _interp_gaps(on, floating, int(round(0.6 * clip.fps)), ramp)
    settle = torch.minimum(gauss_smooth(settle.clamp_min(0.0), ramp / 2), max_settle)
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
    hyper = se3.quaternion_twist_angle(clip.joint_rot[:, knee_j], 2) > 0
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
    two-bone IK (:meth:`~egogeom.synth.kinematics.HumanoidFK.legs_ik`: hip and knee angles with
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
