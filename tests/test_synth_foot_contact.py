"""Foot contacts and leg IK: two_bone_ik, HumanoidFK.legs_ik, foot_contacts, plant_feet."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom.skeleton import FRAME69
from egogeom.synth.humanoid import (
    JOINT_NAMES,
    LINK_NAMES,
    HumanoidFK,
    _quat_to_matrix,
    sample_actor,
    two_bone_ik,
)
from egogeom.synth.motion import (
    CLIP_NAMES,
    Clip,
    foot_contacts,
    load_clip,
    make_motion,
    plant_feet,
)

F64 = torch.float64
ANKLES = [LINK_NAMES.index("right_ankle"), LINK_NAMES.index("left_ankle")]
KNEES = [LINK_NAMES.index("right_knee"), LINK_NAMES.index("left_knee")]
HIPS = [LINK_NAMES.index("right_hip"), LINK_NAMES.index("left_hip")]


def _rz(theta):
    c, s, z, o = torch.cos(theta), torch.sin(theta), torch.zeros_like(theta), torch.ones_like(theta)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*theta.shape, 3, 3)


def _chain_end(root, R, theta, L1, L2):
    """FK of the chain the way HumanoidFK builds a leg: bone along -y, hinge about +z."""
    down = lambda L: torch.tensor([0.0, -L, 0.0], dtype=root.dtype)  # noqa: E731
    knee = root + R @ down(L1)
    return knee, knee + (R @ _rz(theta)) @ down(L2)


vec3 = st.lists(st.floats(-1, 1), min_size=3, max_size=3)


@given(
    vec3, vec3, vec3, st.floats(0.25, 0.5), st.floats(0.25, 0.5), st.floats(0.0, 1.0), st.booleans()
)
def test_two_bone_ik_reaches_and_keeps_the_swivel_plane(
    root, axis, direction, L1, L2, frac, positive
):
    root = torch.tensor(root, dtype=F64)
    axis, d = torch.tensor(axis, dtype=F64), torch.tensor(direction, dtype=F64)
    if axis.norm() < 0.1 or d.norm() < 0.1:
        return
    d = d / d.norm()
    lo, hi = abs(L1 - L2) * 1.001 + 1e-4, 0.99 * (L1 + L2)
    target = root + (lo + frac * (hi - lo)) * d
    bend = 1.0 if positive else -1.0
    R, theta, ok = two_bone_ik(root, axis, target, L1, L2, bend)
    assert bool(ok)
    assert torch.allclose(R.T @ R, torch.eye(3, dtype=F64), atol=1e-12)
    assert float(torch.det(R)) == pytest.approx(1.0, abs=1e-12)
    knee, end = _chain_end(root, R, theta, L1, L2)
    assert float((end - target).norm()) < 1e-9  # the foot exactly on its target
    assert float((knee - root).norm()) == pytest.approx(L1, abs=1e-12)
    assert float(theta) * bend >= 0
    # the new hinge axis is the old one with its component along the leg removed (closest)
    a = axis / axis.norm()
    n = R[:, 2]
    assert abs(float(n @ d)) < 1e-9
    if float((a - (a @ d) * d).norm()) > 1e-3:
        assert float(n @ a) == pytest.approx(math.sqrt(max(0.0, 1 - float(a @ d) ** 2)), abs=1e-9)


def test_two_bone_ik_out_of_reach_and_degenerate_cases():
    L1, L2, s = 0.42, 0.41, 0.002
    root = torch.zeros(4, 3, dtype=F64)
    axis = torch.tensor([[0.0, 0, 1]] * 3 + [[0.0, -1, 0]], dtype=F64)  # the last along the leg
    target = torch.tensor(
        [[0.0, -2.0, 0], [0.3, -0.9, 0.0], [0.0, -0.005, 0], [0, -0.6, 0]], dtype=F64
    )
    R, theta, ok = two_bone_ik(root, axis, target, L1, L2, -1.0, softness=s)
    assert torch.isfinite(R).all() and torch.isfinite(theta).all()
    assert ok.tolist() == [False, False, False, True]
    _, end = _chain_end(root, R, theta, L1, L2)
    dist = end.norm(dim=-1)
    # too far: stretched toward the target, never longer than the bones
    for i in (0, 1):
        assert float(dist[i]) <= L1 + L2 + 1e-12 and float(dist[i]) > (1 - s) * (L1 + L2)
        assert torch.allclose(end[i] / dist[i], target[i] / target[i].norm(), atol=1e-9)
    assert float(dist[2]) == pytest.approx(abs(L1 - L2) * 1.001 + 1e-6, abs=1e-9)  # too close
    assert float((end[3] - target[3]).norm()) < 1e-9  # axis along the leg: any plane, exact end
    # in the soft zone the end falls short by well under half a millimetre
    t = torch.tensor([0.0, -0.9995 * (L1 + L2), 0.0], dtype=F64)
    R, theta, ok = two_bone_ik(
        torch.zeros(3, dtype=F64), torch.tensor([0.0, 0, 1], dtype=F64), t, L1, L2
    )
    _, end = _chain_end(torch.zeros(3, dtype=F64), R, theta, L1, L2)
    assert not bool(ok) and 0 < float((end - t).norm()) < 0.4 * s * (L1 + L2)


def test_two_bone_ik_gradcheck():
    root = torch.tensor([0.1, 0.9, -0.2], dtype=F64)
    axis = torch.tensor([0.1, 0.2, 1.0], dtype=F64)
    target = torch.tensor([0.25, 0.2, -0.1], dtype=F64, requires_grad=True)

    def f(t):
        R, theta, _ = two_bone_ik(root, axis, t, 0.42, 0.41)
        return R, theta

    assert torch.autograd.gradcheck(f, (target,))


@pytest.fixture(scope="module")
def actor_fk():
    actor = sample_actor(np.random.default_rng(5), 2)
    return actor, HumanoidFK(actor, dtype=F64)


def test_legs_ik_on_the_humanoid(actor_fk):
    _, fk = actor_fk
    clip = load_clip("getup_faceup", dtype=F64).slice(0, 60)
    T = fk.link_transforms(clip)
    knee = [JOINT_NAMES.index("right_knee"), JOINT_NAMES.index("left_knee")]
    theta0 = 2 * torch.atan2(clip.joint_rot[:, knee, 3], clip.joint_rot[:, knee, 0])
    bent = (theta0 < -0.3).all(dim=-1)
    assert bent.sum() > 20
    ank = T[:, ANKLES, :3, 3]
    # the current ankles as targets: the same pose
    jr, ok = fk.legs_ik(clip, ank, T_world_link=T)
    T1 = fk.link_transforms(Clip("x", clip.fps, clip.root_pos, clip.root_rot, jr))
    assert ok[bent].all()
    assert (T1[bent] - T[bent]).abs().max() < 1e-6  # (FK goes through Euler angles)
    # moved targets and a turned foot: reached exactly, the foot turned, bones unchanged
    g = torch.Generator().manual_seed(0)
    target = ank + 0.03 * (2 * torch.rand(ank.shape, generator=g, dtype=F64) - 1)
    turn = _quat_to_matrix(torch.tensor([math.cos(0.1), 0.0, math.sin(0.1), 0.0], dtype=F64))
    foot = turn @ T[:, ANKLES, :3, :3]
    jr, ok = fk.legs_ik(clip, target, foot, T_world_link=T)
    T2 = fk.link_transforms(Clip("x", clip.fps, clip.root_pos, clip.root_rot, jr))
    err = (T2[:, ANKLES, :3, 3] - target).norm(dim=-1)
    assert ok[bent].all() and float(err[ok].max()) < 1e-6
    assert (T2[:, ANKLES, :3, :3] - foot)[ok].abs().max() < 1e-6
    for k in range(2):
        for a, b in ((HIPS[k], KNEES[k]), (KNEES[k], ANKLES[k])):
            L0 = (T[:, a, :3, 3] - T[:, b, :3, 3]).norm(dim=-1)
            L2 = (T2[:, a, :3, 3] - T2[:, b, :3, 3]).norm(dim=-1)
            assert (L2 - L0).abs().max() < 1e-12
        # knee plane kept: new hinge axis = old one with the new leg direction removed
        d = target[:, k] - T[:, HIPS[k], :3, 3]
        d = d / d.norm(dim=-1, keepdim=True)
        z0 = T[:, HIPS[k], :3, 2]
        want = z0 - (z0 * d).sum(-1, keepdim=True) * d
        want = want / want.norm(dim=-1, keepdim=True)
        assert (T2[:, HIPS[k], :3, 2] - want)[ok[:, k]].abs().max() < 1e-6
        # the root, torso and arms did not move
    others = [
        i for i, n in enumerate(LINK_NAMES) if not any(s in n for s in ("hip", "knee", "ankle"))
    ]
    assert torch.equal(T2[:, others], T[:, others])
    with pytest.raises(ValueError, match="targets"):
        fk.legs_ik(clip, target[:, :1], T_world_link=T)


def test_foot_contacts_hysteresis_gaps_and_duration():
    fps = 30.0
    T = 40
    h = torch.full((T, 1), 0.3, dtype=F64)
    v = torch.full((T, 1), 1.0, dtype=F64)
    # a stance (frames 5-14) whose ends are only loosely still, a 1-frame lift inside,
    # a 1-frame blip (dropped) at 25 and a loose-only run (never strict) at 30-34
    h[5:15], v[5:15] = 0.0, 0.1
    h[5], v[5] = 0.1, 0.42  # loose: inside the contact by hysteresis
    h[14], v[14] = 0.1, 0.42
    h[9], v[9] = 0.5, 1.0  # a one-frame gap: filled
    h[25], v[25] = 0.0, 0.0  # strict but alone: shorter than the minimum
    h[30:35], v[30:35] = 0.1, 0.35  # loose only: no contact
    c = foot_contacts(h, v, fps)[:, 0]
    assert c.nonzero()[:, 0].tolist() == list(range(5, 15))
    # no hysteresis: only the strictly still frames, the gap left open
    c2 = foot_contacts(h, v, fps, off_height=0.09, off_speed=0.3, gap_seconds=0.0)[:, 0]
    assert c2.nonzero()[:, 0].tolist() == [6, 7, 8, 10, 11, 12, 13]


def _standing(fk, height: float, n: int = 30) -> Clip:
    """n frames of the rest pose (legs straight, soles flat) with the soles ``height`` up."""
    T = fk.link_transforms(
        Clip(
            "s",
            30.0,
            torch.zeros(1, 3, dtype=F64),
            torch.tensor([[1.0, 0, 0, 0]], dtype=F64),
            torch.tensor([[1.0, 0, 0, 0]] * 12, dtype=F64)[None],
        )
    )
    sole = float(fk.foot_heights(T).min())
    pos = torch.tensor([[0.0, height - sole, 0.0]], dtype=F64).repeat(n, 1)
    rot = torch.tensor([[1.0, 0, 0, 0]], dtype=F64).repeat(n, 1)
    jr = torch.tensor([[1.0, 0, 0, 0]], dtype=F64).repeat(n, 12, 1)
    return Clip("stand", 30.0, pos, rot, jr)


def test_unreachable_feet_lower_the_root_within_its_bound(actor_fk):
    _, fk = actor_fk
    for height, drop in ((0.03, 0.03), (0.08, 0.04)):
        clip = _standing(fk, height)
        out, info = plant_feet(clip, fk, max_settle=0.0, max_root_drop=0.04)
        assert info.contacts.all()
        assert float(info.root_drop.max()) <= 0.04 + 1e-12
        assert float(info.root_drop.min()) == pytest.approx(drop, abs=2e-3)
        T = fk.link_transforms(out)
        feet = fk.foot_heights(T)
        if height < 0.04:  # reached: soles on the floor
            assert float(feet.abs().max()) < 1e-3
        else:  # not reached: the legs stretch (not the bones), the soles stay above
            assert float(feet.min()) > height - 0.04 - 0.002
        J, mask = fk.joints(out, T)
        J0, _ = fk.joints(clip)
        bones = [(c, p) for c, p in enumerate(FRAME69.parents) if p >= 0 and mask[c] and mask[p]]
        L = torch.stack([(J[:, c] - J[:, p]).norm(dim=-1) for c, p in bones], -1)
        L0 = torch.stack([(J0[:, c] - J0[:, p]).norm(dim=-1) for c, p in bones], -1)
        assert (L - L0).abs().max() < 1e-9
    # settling (the default) takes a floating standing body down instead, knees kept straight
    out, info = plant_feet(_standing(fk, 0.06), fk)
    assert float(info.root_drop.min()) == pytest.approx(0.06, abs=2e-3)
    assert float(fk.foot_heights(fk.link_transforms(out)).abs().max()) < 1e-3


def _planted(m, fk, T):
    feet = fk.foot_heights(T)
    ank = T[:, ANKLES, :3, 3]
    speed = (ank[1:] - ank[:-1]).norm(dim=-1) * m.fps
    planted = (speed < 0.15) & (feet[1:] < 0.08)
    return feet[1:][planted]


@pytest.mark.parametrize("name", CLIP_NAMES)
def test_planted_feet_are_on_the_floor(name):
    i = CLIP_NAMES.index(name)
    actor = sample_actor(np.random.default_rng(300 + i), i)
    fk = HumanoidFK(actor)
    m = make_motion(np.random.default_rng(40 + i), actor, name, seconds=2.5, fk=fk)
    assert m.contacts.shape == (m.n_frames, 2)
    T = fk.link_transforms(m)
    h = _planted(m, fk, T)
    if h.numel():
        assert float(h.max()) < 0.02  # feet within 2 cm of the floor during stance
    J, mask = fk.joints(m, T)
    assert float(J[:, mask, 1].min()) > -0.01  # no joint below the floor by more than 1 cm
    assert float(fk.lowest_point(T).min()) > -0.01
    bones = [(c, p) for c, p in enumerate(FRAME69.parents) if p >= 0 and mask[c] and mask[p]]
    L = torch.stack([(J[:, c] - J[:, p]).norm(dim=-1) for c, p in bones], dim=-1)
    assert float((L - L[:1]).abs().max()) < 1e-4


def test_concatenated_mirrored_motion_no_pops_and_deterministic():
    actor = sample_actor(np.random.default_rng(9), 3)
    fk = HumanoidFK(actor)
    kw = dict(seconds=3.0, fk=fk, mirror_prob=1.0)
    clips = ["walk", "kick", "spin"]
    a = make_motion(np.random.default_rng(3), actor, clips, **kw)
    b = make_motion(np.random.default_rng(3), actor, clips, **kw)
    assert torch.equal(a.root_pos, b.root_pos) and torch.equal(a.joint_rot, b.joint_rot)
    assert torch.equal(a.contacts, b.contacts)
    assert a.contacts.any(dim=0).all()  # each foot planted some time
    raw = make_motion(np.random.default_rng(3), actor, clips, plant=False, **kw)
    T, T0 = fk.link_transforms(a), fk.link_transforms(raw)
    h = _planted(a, fk, T)
    assert h.numel() > 10 and float(h.max()) < 0.02
    # no pops: the correction's own acceleration (m per frame^2 at 30 fps) stays small next to
    # the motion's (a knee flipping sides or a foot snapping down would be 0.1 - 0.3)
    J, mask = fk.joints(a, T)
    J0, _ = fk.joints(raw, T0)
    acc = lambda x: (x[2:] - 2 * x[1:-1] + x[:-2]).norm(dim=-1)  # noqa: E731
    c = acc((J - J0)[:, mask])
    assert float(c.flatten().quantile(0.99)) < 0.03 and float(c.max()) < 0.1
    assert float(c.max()) < float(acc(J0[:, mask]).max())
    # the reported offset is the root's whole vertical shift
    assert torch.allclose(
        a.root_pos[:, 1] - raw.root_pos[:, 1], a.ground_offset - raw.ground_offset, atol=1e-5
    )
