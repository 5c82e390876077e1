"""make_motion: one action's grounded, augmented motion for one actor."""

import numpy as np
import pytest
import torch

from egogeom.skeleton import FRAME69
from egogeom.synth.actor import sample_actor
from egogeom.synth.body import Body
from egogeom.synth.humanoid import JOINT_NAMES, LINK_NAMES
from egogeom.synth.kinematics import HumanoidFK
from egogeom.synth.motion import make_motion

F64 = torch.float64


def _same_rotation(a, b):
    return torch.minimum((a - b).abs().amax(-1), (a + b).abs().amax(-1))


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
