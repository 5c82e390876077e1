"""Humanoid URDF conversion, per-actor bodies and batched FK (pytorch-kinematics)."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from egogeom.skeleton import FRAME69, MO2CAP2
from egogeom.synth.humanoid import (
    JOINT_NAMES,
    LINK_NAMES,
    SPHERICAL_JOINTS,
    Actor,
    HumanoidFK,
    humanoid_model,
    humanoid_urdf,
    quat_to_euler_xyz,
    read_urdf,
    sample_actor,
    urdf_path,
)
from egogeom.synth.joints import FILLED_JOINTS, frame69_joints, mo2cap2_joints
from egogeom.synth.motion import load_clip


@pytest.fixture(scope="module")
def fk64():
    return HumanoidFK(dtype=torch.float64)


def _rx(a):
    return Rotation.from_euler("x", a).as_matrix()


def test_urdf_is_read_without_nul_and_converted():
    assert "\x00" not in read_urdf()
    assert 'type="spherical"' in read_urdf()
    text = humanoid_urdf()
    assert "spherical" not in text and "\x00" not in text
    fk = HumanoidFK()
    names = fk.chain.get_joint_parameter_names()
    assert len(names) == 3 * len(SPHERICAL_JOINTS) + 4 == 28


def test_default_body_size_matches_design():
    m = humanoid_model()
    assert m.standing_height == pytest.approx(1.62, abs=0.01)
    assert m.head_radius == pytest.approx(0.41 * 0.25)
    # the right hip is at +z (the body's right), the face looks along +x
    assert m.joint("right_hip").origin[2] > 0 > m.joint("left_hip").origin[2]
    assert Actor(scale=1.1).height == pytest.approx(1.1 * m.standing_height, rel=1e-9)


def test_actor_validation_and_sampling():
    with pytest.raises(ValueError, match="Actor.scale"):
        Actor(scale=0.0)
    with pytest.raises(ValueError, match="palette"):
        Actor(palette=((0.0, 0.0, 0.0),))
    a = sample_actor(np.random.default_rng(5), 3)
    assert a == sample_actor(np.random.default_rng(5), 3)
    assert a.id == 3
    scales = [sample_actor(np.random.default_rng(s), s).scale for s in range(40)]
    assert 0.85 <= min(scales) and max(scales) <= 1.15 and max(scales) - min(scales) > 0.15
    for c in a.palette:
        assert all(0.0 <= v <= 1.0 for v in c)


def _euler_matrix(e):
    a, b, c = e
    return Rotation.from_euler("XYZ", [a, b, c]).as_matrix()  # intrinsic x, y, z


@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1))
def test_quat_to_euler_xyz_reproduces_rotation(q):
    q = torch.tensor(q, dtype=torch.float64)
    e = quat_to_euler_xyz(q).numpy()
    qn = (q / q.norm()).numpy()
    ref = Rotation.from_quat([qn[1], qn[2], qn[3], qn[0]]).as_matrix()
    np.testing.assert_allclose(_euler_matrix(e), ref, atol=1e-9)


@given(
    st.floats(-math.pi, math.pi),
    st.floats(-math.pi, math.pi),
    st.sampled_from([math.pi / 2, -math.pi / 2]),
)
def test_quat_to_euler_xyz_at_gimbal_lock(a, c, b):
    R = Rotation.from_euler("XYZ", [a, b, c])
    x, y, z, w = R.as_quat()
    e = quat_to_euler_xyz(torch.tensor([w, x, y, z], dtype=torch.float64)).numpy()
    np.testing.assert_allclose(_euler_matrix(e), R.as_matrix(), atol=1e-7)


def _reference_fk(clip, model):
    """Independent FK: quaternion matrices chained along the URDF tree (no pytorch-kinematics)."""

    def mat(q):
        w, x, y, z = q / np.linalg.norm(q)
        return Rotation.from_quat([x, y, z, w]).as_matrix()

    out = np.zeros((clip.n_frames, len(LINK_NAMES), 4, 4))
    jr = clip.joint_rot.double().numpy()
    for t in range(clip.n_frames):
        world = {}
        T = np.eye(4)
        T[:3, :3] = mat(clip.root_rot[t].double().numpy())
        T[:3, 3] = clip.root_pos[t].double().numpy()
        world["root"] = T
        for j in model.joints:
            if j.child == "root":
                continue
            local = np.eye(4)
            local[:3, 3] = j.origin
            if j.name in JOINT_NAMES:
                local[:3, :3] = mat(jr[t, JOINT_NAMES.index(j.name)])
            world[j.child] = world[j.parent] @ local
        for i, n in enumerate(LINK_NAMES):
            out[t, i] = world[n]
    return out


@pytest.mark.parametrize("name", ["walk", "cartwheel", "backflip", "getup_facedown"])
def test_fk_matches_quaternion_reference(fk64, name):
    clip = load_clip(name, dtype=torch.float64).slice(0, 40)
    T = fk64.link_transforms(clip).numpy()
    # pytorch-kinematics parses URDF numbers in float32 before casting: ~1e-8 m
    np.testing.assert_allclose(T, _reference_fk(clip, fk64.model), atol=1e-7)


def test_fk_matches_pybullet(fk64):
    pybullet = pytest.importorskip("pybullet")  # part of the synth extra, always installed with it
    cid = pybullet.connect(pybullet.DIRECT)
    try:
        h = pybullet.loadURDF(str(urdf_path()), globalScaling=0.25, physicsClientId=cid)
        info = [
            pybullet.getJointInfo(h, i, physicsClientId=cid)
            for i in range(pybullet.getNumJoints(h, physicsClientId=cid))
        ]
        jid = {x[1].decode(): x[0] for x in info}
        lid = {x[12].decode(): x[0] for x in info}
        for name in ("run", "spinkick", "roll"):
            clip = load_clip(name, dtype=torch.float64)
            T = fk64.link_transforms(clip)
            for t in range(0, clip.n_frames, 9):
                w, x, y, z = clip.root_rot[t].tolist()
                pybullet.resetBasePositionAndOrientation(
                    h, clip.root_pos[t].tolist(), [x, y, z, w], physicsClientId=cid
                )
                for k, j in enumerate(JOINT_NAMES):
                    q = clip.joint_rot[t, k].tolist()
                    if j in SPHERICAL_JOINTS:
                        pybullet.resetJointStateMultiDof(
                            h, jid[j], [q[1], q[2], q[3], q[0]], physicsClientId=cid
                        )
                    else:
                        pybullet.resetJointState(
                            h, jid[j], 2 * math.atan2(q[3], q[0]), physicsClientId=cid
                        )
                for i, n in enumerate(LINK_NAMES[1:], start=1):
                    st_ = pybullet.getLinkState(
                        h, lid[n], computeForwardKinematics=True, physicsClientId=cid
                    )
                    np.testing.assert_allclose(st_[4], T[t, i, :3, 3].numpy(), atol=2e-6)
                    x, y, z, w = st_[5]
                    np.testing.assert_allclose(
                        Rotation.from_quat([x, y, z, w]).as_matrix(),
                        T[t, i, :3, :3].numpy(),
                        atol=2e-5,
                    )
    finally:
        pybullet.disconnect(cid)


def test_fk_float32_close_to_float64_and_rigid(fk64):
    clip = load_clip("dance_a")
    T32 = HumanoidFK().link_transforms(clip)
    assert T32.dtype == torch.float32 and T32.shape == (clip.n_frames, len(LINK_NAMES), 4, 4)
    T64 = fk64.link_transforms(clip)
    assert (T32.double() - T64).abs().max() < 1e-5
    R = T64[..., :3, :3]
    eye = torch.eye(3, dtype=torch.float64)
    assert (R.transpose(-1, -2) @ R - eye).abs().max() < 1e-12
    assert torch.allclose(torch.linalg.det(R), torch.ones(()).double())


def test_rest_pose_axes(fk64):
    from egogeom.synth.motion import Clip

    q = torch.zeros(1, 12, 4, dtype=torch.float64)
    q[..., 0] = 1
    clip = Clip(
        "rest",
        30.0,
        torch.tensor([[0.0, 0.9, 0.0]], dtype=torch.float64),
        torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64),
        q,
    )
    head = fk64.head(clip)
    np.testing.assert_allclose(head.forward[0].numpy(), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(head.up[0].numpy(), [0, 1, 0], atol=1e-12)
    assert head.radius == pytest.approx(0.1025)
    J, mask = fk64.joints(clip)
    names = FRAME69.names
    assert J[0, names.index("RightUpLeg"), 2] > 0 > J[0, names.index("LeftUpLeg"), 2]
    assert J[0, names.index("LeftToeBase"), 0] > J[0, names.index("LeftFoot"), 0]  # toes forward
    assert (
        J[0, names.index("Head_end"), 1]
        > J[0, names.index("Head"), 1]
        > J[0, names.index("Neck"), 1]
    )


def test_joints_fill_mo2cap2_and_order(fk64):
    clip = load_clip("kick", dtype=torch.float64)
    T = fk64.link_transforms(clip)
    J, mask = fk64.joints(clip, T)
    assert J.shape == (clip.n_frames, 69, 3) and mask.shape == (69,) and mask.dtype == torch.bool
    for n in MO2CAP2.names:
        assert mask[FRAME69.index(n)], n
    assert set(FILLED_JOINTS) == {n for n, m in zip(FRAME69.names, mask.tolist(), strict=True) if m}
    assert len(FILLED_JOINTS) == 69 - 42  # everything but the fingers and the hand ends
    assert torch.isfinite(J).all()
    # fingers sit at their wrist
    assert torch.allclose(J[:, FRAME69.index("LeftHandIndex2")], J[:, FRAME69.index("LeftHand")])
    m15 = mo2cap2_joints(T, fk64.model)
    assert torch.equal(m15, J[:, list(FRAME69.indices(MO2CAP2.names))])
    # joints at URDF joint origins are the link origins
    assert torch.allclose(
        J[:, FRAME69.index("RightLeg")], T[:, LINK_NAMES.index("right_knee"), :3, 3]
    )
    with pytest.raises(ValueError, match="T_world_link"):
        frame69_joints(T[:, :3])


@pytest.mark.parametrize("seed", [0, 1])
def test_bone_lengths_constant_and_scale_with_actor(seed):
    actor = sample_actor(np.random.default_rng(seed), seed)
    clip = load_clip("cartwheel", dtype=torch.float64)
    J, mask = HumanoidFK(actor, dtype=torch.float64).joints(clip)
    bones = [(c, p) for c, p in enumerate(FRAME69.parents) if p >= 0 and mask[c] and mask[p]]
    L = torch.stack([(J[:, c] - J[:, p]).norm(dim=-1) for c, p in bones], dim=-1)  # (T, B)
    assert (L - L[:1]).abs().max() < 1e-9
    J0, _ = HumanoidFK(dtype=torch.float64).joints(clip)
    L0 = torch.stack([(J0[:, c] - J0[:, p]).norm(dim=-1) for c, p in bones], dim=-1)
    up = FRAME69.index("LeftLeg"), FRAME69.index("LeftUpLeg")
    thigh = bones.index(up)
    assert L[0, thigh] / L0[0, thigh] == pytest.approx(
        actor.scale * actor.leg, rel=1e-7
    )  # float32 URDF parse


def test_lowest_point_matches_mesh(fk64):
    from egogeom.synth.body import Body

    clip = load_clip("roll", dtype=torch.float64).slice(0, 60)
    T = fk64.link_transforms(clip)
    low = fk64.lowest_point(T)
    body = Body()
    v = body.posed_vertices_batch(T)
    mesh_low = v[..., 1].min(dim=-1).values
    # the mesh is inscribed in the shapes: never lower, and only a tessellation error higher
    assert (mesh_low >= low - 1e-9).all()
    assert (mesh_low - low).max() < 0.01
    feet = fk64.foot_heights(T)
    assert feet.shape == (clip.n_frames, 2) and (feet >= low[:, None] - 1e-12).all()
