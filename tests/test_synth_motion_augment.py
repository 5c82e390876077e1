"""Clip edits: mirror, heading, time warp, concatenation, splicing, perturbations, curved paths."""

import math

import numpy as np
import pytest
import torch

from egogeom.skeleton import FRAME69
from egogeom.synth.clips import load_clip
from egogeom.synth.humanoid import JOINT_NAMES, LINK_NAMES
from egogeom.synth.kinematics import HumanoidFK
from egogeom.synth.motion_augment import (
    HINGE_LIMITS_DEG,
    LOWER_JOINTS,
    UPPER_JOINTS,
    concatenate,
    curve_path,
    heading,
    mirror,
    perturb_joints,
    repeat,
    rotate_heading,
    set_heading,
    splice,
    time_warp,
    translate,
)

F64 = torch.float64


@pytest.fixture(scope="module")
def fk():
    return HumanoidFK(dtype=torch.float64)


def _same_rotation(a, b):
    return torch.minimum((a - b).abs().amax(-1), (a + b).abs().amax(-1))


def _joints(fk, clip):
    J, mask = fk.joints(clip)
    return J[:, mask]


def test_mirror_reflects_joints_and_is_an_involution(fk):
    c = load_clip("spinkick", dtype=torch.float64)
    m = mirror(c)
    mm = mirror(m)
    assert torch.allclose(mm.joint_rot, c.joint_rot) and torch.allclose(mm.root_pos, c.root_pos)
    J, mask = fk.joints(c)
    Jm, _ = fk.joints(m)
    swap = torch.tensor(
        FRAME69.mirror_indices() if hasattr(FRAME69, "mirror_indices") else _swap_indices()
    )
    expect = J[:, swap] * torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)
    assert (Jm[:, mask] - expect[:, mask]).abs().max() < 1e-7


def _swap_indices():
    names = FRAME69.names
    out = []
    for n in names:
        other = n.replace("Left", "@").replace("Right", "Left").replace("@", "Right")
        out.append(names.index(other))
    return out


def test_heading_rotation_and_translation_are_rigid(fk):
    c = load_clip("dance_b", dtype=torch.float64).slice(0, 40)
    h = set_heading(c, 1.0)
    assert float(heading(h, 0)) == pytest.approx(1.0, abs=1e-9)
    J, Jh = _joints(fk, c), _joints(fk, h)
    d = lambda X: torch.cdist(X, X, compute_mode="donot_use_mm_for_euclid_dist")  # noqa: E731
    assert (d(J) - d(Jh)).abs().max() < 1e-9
    assert torch.allclose(J[..., 1], Jh[..., 1], atol=1e-9)  # heights unchanged
    t = translate(c, [0.5, 0.0, -2.0])
    assert torch.allclose(
        _joints(fk, t), J + torch.tensor([0.5, 0.0, -2.0], dtype=torch.float64), atol=1e-9
    )
    # rotating by a full turn changes nothing
    assert torch.allclose(_joints(fk, rotate_heading(c, 2 * math.pi)), J, atol=1e-9)


def test_time_warp():
    c = load_clip("walk", dtype=torch.float64)
    same = time_warp(c, 1.0)
    assert torch.allclose(same.root_pos, c.root_pos) and same.n_frames == c.n_frames
    fast = time_warp(c, 2.0)
    assert fast.n_frames == (c.n_frames - 1) // 2 + 1
    assert torch.allclose(fast.root_pos, c.root_pos[::2][: fast.n_frames], atol=1e-9)
    wob = time_warp(c, 1.0, wobble=0.2, rng=np.random.default_rng(0))
    assert abs(wob.n_frames - c.n_frames) < 0.5 * c.n_frames
    with pytest.raises(ValueError, match="speed"):
        time_warp(c, 0.0)


def test_concatenate_aligns_and_blends(fk):
    a, b = load_clip("walk", dtype=torch.float64), load_clip("punch", dtype=torch.float64)
    c = concatenate([a, b], blend_seconds=0.2)
    n = 6
    assert c.n_frames == a.n_frames + b.n_frames - n
    assert c.sources == ("walk", "punch") and c.name == "walk+punch"
    assert c.segment[0] == 0 and c.segment[-1] == 1
    # continuous: no jump in joints bigger than the clips' own frame-to-frame motion
    J = _joints(fk, c)
    step = (J[1:] - J[:-1]).norm(dim=-1).max(dim=-1).values
    own = max(float((_joints(fk, x)[1:] - _joints(fk, x)[:-1]).norm(dim=-1).max()) for x in (a, b))
    assert float(step.max()) < 1.5 * own
    # a looping clip repeats seamlessly and keeps travelling forward
    r = repeat(a, 4.0)
    assert r.duration == pytest.approx(4.0, abs=1 / 30)
    Jr = _joints(fk, r)
    assert float((Jr[1:] - Jr[:-1]).norm(dim=-1).max()) < 1.2 * float(
        (_joints(fk, a)[1:] - _joints(fk, a)[:-1]).norm(dim=-1).max()
    )
    assert float(r.root_pos[-1, 0] - r.root_pos[0, 0]) > 3.0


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
    from egogeom.synth.motion_augment import concatenate, time_warp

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
