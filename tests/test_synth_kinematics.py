"""Batched FK of the humanoid (against an independent reference and pybullet), its joints, and
leg IK (two_bone_ik, HumanoidFK.legs_ik)."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from egogeom import se3
from egogeom.skeleton import FRAME69, MO2CAP2
from egogeom.synth.actor import sample_actor
from egogeom.synth.clips import Clip, load_clip
from egogeom.synth.humanoid import JOINT_NAMES, LINK_NAMES, SPHERICAL_JOINTS
from egogeom.synth.joints import FILLED_JOINTS, frame69_joints, mo2cap2_joints
from egogeom.synth.kinematics import HumanoidFK, two_bone_ik
from egogeom.synth.urdf import urdf_path

F64 = torch.float64


@pytest.fixture(scope="module")
def fk64():
    return HumanoidFK(dtype=torch.float64)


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
    from egogeom.synth.clips import Clip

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
    turn = se3.quaternion_to_matrix(
        torch.tensor([math.cos(0.1), 0.0, math.sin(0.1), 0.0], dtype=F64)
    )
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
