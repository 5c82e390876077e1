"""Grounding and foot contact: ground_offset, foot_contacts, plant_feet."""

import math

import numpy as np
import pytest
import torch

from egogeom.skeleton import FRAME69
from egogeom.synth.actor import sample_actor
from egogeom.synth.clips import CLIP_NAMES, Clip
from egogeom.synth.contact import foot_contacts, ground_offset, plant_feet
from egogeom.synth.humanoid import LINK_NAMES
from egogeom.synth.kinematics import HumanoidFK
from egogeom.synth.motion import make_motion

F64 = torch.float64


ANKLES = [LINK_NAMES.index("right_ankle"), LINK_NAMES.index("left_ankle")]


@pytest.fixture(scope="module")
def actor_fk():
    actor = sample_actor(np.random.default_rng(5), 2)
    return actor, HumanoidFK(actor, dtype=F64)


def test_ground_offset_keeps_flight_arcs():
    fps = 30.0
    t = torch.arange(90) / fps
    # stand (noisy by 1 cm), jump 40 cm, stand
    arc = torch.where((t > 1) & (t < 2), 0.4 * torch.sin(math.pi * (t - 1)), torch.zeros_like(t))
    low = 0.05 + 0.01 * torch.sin(7 * t) + arc
    off = ground_offset(low.double(), fps)
    out = low.double() + off
    assert float(out.min()) >= -1e-12
    assert float(out[(t < 0.8) | (t > 2.2)].max()) < 0.012
    assert float(out.max()) == pytest.approx(0.4, abs=0.03)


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
