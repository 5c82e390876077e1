"""More motion from the same clips: upper/lower splicing, per-joint perturbations, curved paths,
and that grounding, foot contact and camera clearance still hold with them."""

import math

import numpy as np
import pytest
import torch

from egogeom.skeleton import FRAME69
from egogeom.synth import generate as G
from egogeom.synth.body import Body
from egogeom.synth.humanoid import JOINT_NAMES, LINK_NAMES, HumanoidFK, sample_actor
from egogeom.synth.motion import (
    HINGE_LIMITS_DEG,
    LOWER_JOINTS,
    UPPER_JOINTS,
    UPRIGHT_CLIPS,
    curve_path,
    heading,
    load_clip,
    make_motion,
    perturb_joints,
    splice,
)

F64 = torch.float64


def _same_rotation(a, b):
    return torch.minimum((a - b).abs().amax(-1), (a + b).abs().amax(-1))


def test_splice_keeps_lower_body_of_a_and_upper_of_b():
    a = load_clip("walk", dtype=F64)
    b = load_clip("punch", dtype=F64)
    s = splice(a, b)
    assert s.n_frames == a.n_frames
    assert torch.equal(s.root_pos, a.root_pos) and torch.equal(s.root_rot, a.root_rot)
    lo = [JOINT_NAMES.index(j) for j in LOWER_JOINTS]
    up = [JOINT_NAMES.index(j) for j in UPPER_JOINTS]
    assert torch.equal(s.joint_rot[:, lo], a.joint_rot[:, lo])
    n = min(a.n_frames, b.n_frames)
    assert float(_same_rotation(s.joint_rot[:n, up], b.joint_rot[:n, up]).max()) < 1e-12
    # a short upper clip is looped to the lower one's length
    long = splice(
        load_clip("run", dtype=F64)
        .slice(0, 10)
        .__class__(
            "long",
            30.0,
            a.root_pos.repeat(3, 1),
            a.root_rot.repeat(3, 1),
            a.joint_rot.repeat(3, 1, 1),
        ),
        b,
    )
    assert long.n_frames == 3 * a.n_frames
    # a time-warped donor much shorter than the motion is looped until it covers it
    from egogeom.synth.motion import concatenate, time_warp

    walks = concatenate([a] * 6, 0.3)
    for name in ("jump", "kick", "spin"):
        assert splice(walks, time_warp(load_clip(name, dtype=F64), 1.15)).n_frames == walks.n_frames
    # the chest split: the FK of the spliced clip has A's legs and B's arms (relative to pelvis)
    fk = HumanoidFK(dtype=F64)
    Ts, Ta, Tb = fk.link_transforms(s), fk.link_transforms(a), fk.link_transforms(b)
    rel = lambda T, link: torch.linalg.solve(T[:n, 0], T[:n, LINK_NAMES.index(link)])  # noqa: E731
    assert torch.allclose(rel(Ts, "left_ankle"), rel(Ta, "left_ankle"), atol=1e-9)
    assert torch.allclose(rel(Ts, "right_wrist"), rel(Tb, "right_wrist"), atol=1e-9)


def test_perturbations_stay_within_limits_and_are_smooth():
    clip = load_clip("dance_a", dtype=F64)
    out, added = perturb_joints(clip, np.random.default_rng(3), 10.0)
    again, _ = perturb_joints(clip, np.random.default_rng(3), 10.0)
    assert torch.equal(out.joint_rot, again.joint_rot)
    neck = JOINT_NAMES.index("neck")
    assert torch.equal(out.joint_rot[:, neck], clip.joint_rot[:, neck])  # the head motion's
    for name, (lo, hi) in HINGE_LIMITS_DEG.items():
        i = JOINT_NAMES.index(name)
        own = torch.rad2deg(2 * torch.atan2(clip.joint_rot[:, i, 3], clip.joint_rot[:, i, 0]))
        new = torch.rad2deg(2 * torch.atan2(out.joint_rot[:, i, 3], out.joint_rot[:, i, 0]))
        inside = (own >= lo) & (own <= hi)
        assert ((new >= lo - 1e-9) & (new <= hi + 1e-9))[inside].all(), name
        assert float((new - own).abs().max()) <= 25.0 + 1e-6
    # spherical joints: each axis of the added rotation within 2.5 std, smooth in time
    sph = [JOINT_NAMES.index(j) for j in JOINT_NAMES if j not in HINGE_LIMITS_DEG and j != "neck"]
    assert float(added[:, sph].abs().max()) <= math.radians(25.0) + 1e-9
    assert float(added[:, sph].abs().max()) > math.radians(5.0)  # it does something
    a = added[:, sph]
    acc = (a[2:] - 2 * a[1:-1] + a[:-2]).abs().max()
    assert float(acc) < math.radians(1.0)  # per frame^2 at 30 fps: no jumps


def test_curve_path_turns_the_heading_and_keeps_speeds():
    clip = load_clip("walk", dtype=F64)
    same = curve_path(clip, torch.zeros(clip.n_frames, dtype=F64))
    assert torch.allclose(same.root_pos, clip.root_pos) and torch.allclose(
        same.root_rot, clip.root_rot
    )
    rate = torch.full((clip.n_frames,), math.radians(30.0), dtype=F64)
    turned = curve_path(clip, rate)
    dh = heading(turned, None) - heading(clip, None)
    dh = torch.atan2(torch.sin(dh), torch.cos(dh))
    expected = math.radians(30.0) * torch.arange(clip.n_frames, dtype=F64) / clip.fps
    expected = torch.atan2(torch.sin(expected), torch.cos(expected))
    assert torch.allclose(dh, expected, atol=1e-6)
    step = lambda c: (c.root_pos[1:] - c.root_pos[:-1])[:, [0, 2]].norm(dim=-1)  # noqa: E731
    assert torch.allclose(step(turned), step(clip), atol=1e-9)
    assert torch.allclose(turned.root_pos[:, 1], clip.root_pos[:, 1])
    assert torch.equal(turned.joint_rot, clip.joint_rot)
    # a straight walk becomes a curve: its end is off the straight line
    chord = (turned.root_pos[-1] - clip.root_pos[-1])[[0, 2]].norm()
    assert float(chord) > 0.2


@pytest.mark.parametrize(
    "clips,upper", [(["walk"], "punch"), (["run", "kick"], "dance_a"), (["dance_b"], "spin")]
)
def test_augmented_motion_is_grounded_planted_and_keeps_the_camera_out(clips, upper):
    actor = sample_actor(np.random.default_rng(21), 5)
    fk = HumanoidFK(actor, dtype=F64)
    m = make_motion(
        np.random.default_rng(8),
        actor,
        clips,
        seconds=3.0,
        fk=fk,
        dtype=F64,
        upper=upper,
        perturb_deg=8.0,
        turn_deg=40.0,
    )
    T = fk.link_transforms(m)
    J, mask = fk.joints(m, T)
    assert float(J[:, mask, 1].min()) > -0.01  # grounded
    assert float(fk.lowest_point(T).min()) > -0.01
    feet = fk.foot_heights(T)
    ank = T[:, [LINK_NAMES.index("right_ankle"), LINK_NAMES.index("left_ankle")], :3, 3]
    speed = (ank[1:] - ank[:-1]).norm(dim=-1) * m.fps
    planted = (speed < 0.15) & (feet[1:] < 0.08)
    if clips == ["walk"]:
        assert planted.sum() > 5  # a curved walk still plants its feet
    if planted.any():
        assert float(feet[1:][planted].max()) < 0.02  # a still foot is on the floor
    bones = [(c, p) for c, p in enumerate(FRAME69.parents) if p >= 0 and mask[c] and mask[p]]
    L = torch.stack([(J[:, c] - J[:, p]).norm(dim=-1) for c, p in bones], -1)
    assert float((L - L[:1]).abs().max()) < 1e-6  # bone lengths
    head = fk.head(m, T)
    cam = head.centre + (head.radius + 0.02) * head.forward
    assert (Body(actor).signed_distance(cam[:, None], T)[:, 0] > 0).all()
    # the spine and arms are not the first clip's: they follow the donor
    plain = make_motion(np.random.default_rng(8), actor, clips, seconds=3.0, fk=fk, dtype=F64)
    up = [JOINT_NAMES.index(j) for j in ("right_shoulder", "left_elbow")]
    assert float(_same_rotation(m.joint_rot[:, up], plain.joint_rot[:, up]).max()) > 0.1


def test_generator_splices_and_augments_by_default(tmp_path):
    pre = G.get_preset("small")
    plan = G.plan_dataset(pre, 0)
    spliced = [s for s in plan if s.upper is not None]
    assert 0.1 < len(spliced) / len(plan) < 0.6
    for s in spliced:
        assert all(c in UPRIGHT_CLIPS for c in s.clips) and s.upper in UPRIGHT_CLIPS
        assert s.name.endswith(f"+{s.upper}") and s.upper != s.clips[0]
    assert all(s.upper is None for s in G.plan_dataset(G.get_preset("small", splice_prob=0.0), 0))
    with pytest.raises(ValueError, match="perturb_deg"):
        G.get_preset("tiny", perturb_deg=-1.0)
    # one small spliced action end to end: camera clearance kept, stored, checked
    cfg = dict(n_actors=6, sessions=1, actions=2, frames=20, resolution=32, clips=(1, 1))
    p = G.get_preset("tiny", **cfg)
    spec = next(s for s in G.plan_dataset(p, 3) if s.upper is not None)
    attempt, clearance = G.motion_draw(p, 3, spec)
    assert clearance >= p.min_clearance
