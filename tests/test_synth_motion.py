"""DeepMimic clips, augmentation, head motion and grounding."""

import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom.skeleton import FRAME69
from egogeom.synth.humanoid import JOINT_NAMES, LINK_NAMES, HumanoidFK, sample_actor
from egogeom.synth.motion import (
    CLIP_NAMES,
    HEAD_LIMITS_DEG,
    _euler_yzx,
    add_head_motion,
    clip_path,
    concatenate,
    ground_offset,
    heading,
    load_clip,
    make_motion,
    mirror,
    quat_slerp,
    repeat,
    resample,
    rotate_heading,
    set_heading,
    smooth_noise,
    time_warp,
    translate,
)

NECK = JOINT_NAMES.index("neck")


@pytest.fixture(scope="module")
def fk():
    return HumanoidFK(dtype=torch.float64)


def test_all_15_clips_load():
    assert len(CLIP_NAMES) == 15 and len(set(CLIP_NAMES)) == 15
    total = 0.0
    for name in CLIP_NAMES:
        c = load_clip(name)
        frames = json.loads(clip_path(name).read_text())["Frames"]
        assert c.fps == 30.0 and c.root_pos.dtype == torch.float32
        assert c.duration == pytest.approx(sum(f[0] for f in frames[:-1]), abs=1 / 30)
        assert torch.allclose(c.joint_rot.norm(dim=-1), torch.ones(()), atol=1e-5)
        # no sign flips between neighbouring frames
        assert ((c.joint_rot[1:] * c.joint_rot[:-1]).sum(-1) > 0).all()
        total += c.duration
    assert 30 < total < 40  # "~35 s" of real motion
    with pytest.raises(ValueError, match="clip name"):
        load_clip("moonwalk")


def test_resample_at_native_rate_reproduces_file():
    frames = np.array(json.loads(clip_path("walk").read_text())["Frames"])
    c = load_clip("walk", fps=1 / frames[0, 0], dtype=torch.float64)
    assert c.n_frames == len(frames)
    np.testing.assert_allclose(c.root_pos.numpy(), frames[:, 1:4], atol=1e-9)
    q = frames[:, 4:8] / np.linalg.norm(frames[:, 4:8], axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs((c.root_rot.numpy() * q).sum(-1)), 1.0, atol=1e-9)
    knee = frames[:, 8 + 12]  # duration, root pos, root quat, chest, neck, right hip, right knee
    np.testing.assert_allclose(
        2 * torch.atan2(c.joint_rot[:, 3, 3], c.joint_rot[:, 3, 0]).numpy(), knee, atol=1e-9
    )
    up = resample(c, 2 * c.fps)
    assert torch.allclose(up.root_pos[::2], c.root_pos[: up.root_pos[::2].shape[0]], atol=1e-9)


@given(st.lists(st.floats(-1, 1), min_size=8, max_size=8), st.floats(0, 1))
def test_slerp_properties(v, t):
    a = torch.tensor(v[:4], dtype=torch.float64)
    b = torch.tensor(v[4:], dtype=torch.float64)
    if a.norm() < 0.1 or b.norm() < 0.1:
        return
    a, b = a / a.norm(), b / b.norm()
    q = quat_slerp(a, b, torch.tensor(t, dtype=torch.float64))
    assert abs(float(q.norm()) - 1) < 1e-12
    assert torch.allclose(
        quat_slerp(a, b, torch.tensor(0.0, dtype=torch.float64)).abs(), a.abs(), atol=1e-9
    ) or torch.allclose(quat_slerp(a, b, torch.tensor(0.0, dtype=torch.float64)), a, atol=1e-9)
    # constant angular speed: angle(a, q) = t * angle(a, b)
    ang = lambda x, y: 2 * torch.acos((x * y).sum().abs().clamp(max=1.0))  # noqa: E731
    assert float(ang(a, q)) == pytest.approx(t * float(ang(a, b)), abs=1e-6)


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


def test_smooth_noise_is_unit_variance_and_smooth():
    x = smooth_noise(np.random.default_rng(1), 20000, 30.0, 0.5, dims=2)
    assert x.shape == (20000, 2)
    assert float(x.std()) == pytest.approx(1.0, abs=0.1)
    assert float((x[1:] - x[:-1]).abs().max()) < 0.3


def test_head_motion_statistics_and_limits():
    c = repeat(load_clip("walk", dtype=torch.float64), 120.0)
    h, added = add_head_motion(c, np.random.default_rng(2))
    assert added.shape == (c.n_frames, 3)
    assert float(added[:, 0].mean()) == pytest.approx(math.radians(-19), abs=math.radians(6))
    assert float(added[:, 1].std()) == pytest.approx(math.radians(25), rel=0.35)
    e = torch.rad2deg(_euler_yzx(h.joint_rot[:, NECK]))  # yaw, pitch, roll
    for k, col in (("yaw", 0), ("pitch", 1), ("roll", 2)):
        lo, hi = HEAD_LIMITS_DEG[k]
        assert lo - 1e-6 <= float(e[:, col].min()) and float(e[:, col].max()) <= hi + 1e-6
    # smooth: at most a few degrees per frame at 30 fps
    d = 2 * torch.acos((h.joint_rot[1:, NECK] * h.joint_rot[:-1, NECK]).sum(-1).abs().clamp(max=1))
    assert float(torch.rad2deg(d).max()) < 6.0
    # only the neck changed
    others = [i for i in range(12) if i != NECK]
    assert torch.equal(h.joint_rot[:, others], c.joint_rot[:, others])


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


@pytest.mark.parametrize(
    "name", ["walk", "run", "jump", "cartwheel", "backflip", "roll", "punch", "dance_a", "crawl"]
)
def test_make_motion_acceptance(name):
    actor = sample_actor(np.random.default_rng(11), 4)
    fk = HumanoidFK(actor, dtype=torch.float32)
    m = make_motion(np.random.default_rng(0), actor, name, seconds=2.0, fk=fk)
    assert m.actor == actor and m.n_frames == 61 and m.head_angles.shape == (61, 3)
    T = fk.link_transforms(m)
    J, mask = fk.joints(m, T)
    # no joint (nor any part of the body) below the floor by more than 1 cm
    assert float(J[:, mask, 1].min()) > -0.01
    assert float(fk.lowest_point(T).min()) > -0.01
    # bone lengths constant
    bones = [(c, p) for c, p in enumerate(FRAME69.parents) if p >= 0 and mask[c] and mask[p]]
    L = torch.stack([(J[:, c] - J[:, p]).norm(dim=-1) for c, p in bones], dim=-1)
    assert float((L - L[:1]).abs().max()) < 1e-4
    # head camera (2 cm in front of the head sphere) never inside the body
    from egogeom.synth.body import Body

    head = fk.head(m, T)
    cam = head.centre + (head.radius + 0.02) * head.forward
    assert (Body(actor).signed_distance(cam[:, None], T)[:, 0] > 0).all()


def test_make_motion_is_deterministic_and_grounded_in_stance():
    actor = sample_actor(np.random.default_rng(1), 1)
    a = make_motion(np.random.default_rng(7), actor, ["walk", "kick"], seconds=3.0)
    b = make_motion(np.random.default_rng(7), actor, ["walk", "kick"], seconds=3.0)
    assert torch.equal(a.root_pos, b.root_pos) and torch.equal(a.joint_rot, b.joint_rot)
    assert a.sources[:2] == ("walk", "kick")
    fk = HumanoidFK(actor)
    T = fk.link_transforms(a)
    feet = fk.foot_heights(T)
    ank = T[:, [LINK_NAMES.index("right_ankle"), LINK_NAMES.index("left_ankle")], :3, 3]
    speed = (ank[1:] - ank[:-1]).norm(dim=-1) * a.fps
    # a foot that is still and near the floor is planted on it (within 2 cm)
    planted = (speed < 0.15) & (feet[1:] < 0.08)
    assert planted.sum() > 10
    assert float(feet[1:][planted].max()) < 0.02
