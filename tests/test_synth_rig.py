"""The synthetic headset rig: frames, axes, image circle, mount jitter."""

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom import frames, se3
from egogeom.cameras.kannala_brandt import KannalaBrandt
from egogeom.synth.rig import HeadsetRig, default_rig, device_extrinsics, head_to_device

HEAD_RADIUS_MAX = 0.1025 * 1.15  # DeepMimic head sphere at the largest actor scale


def _head_pose(yaw=0.0, pitch=0.0, roll=0.0, pos=(0.3, 1.52, -0.2)):
    """T_world_head: head frame x forward, y up, z right; yaw about world y, pitch about head z."""
    from egogeom.synth.rig import rotation_x, rotation_y, rotation_z

    R = rotation_y(yaw) @ rotation_z(pitch) @ rotation_x(roll)
    return se3.from_Rt(R, torch.tensor(pos, dtype=torch.float64))


def test_rig_transforms_are_rigid_and_M_is_the_average():
    rig = default_rig(64)
    for T in (rig.T_head_device, rig.T_device_left, rig.T_device_right, rig.T_head_left):
        assert bool(se3.is_rigid(T, 1e-12))
    poses = rig.poses(_head_pose(0.4, -0.3, 0.1))
    M = frames.middle_frame(poses["left"], poses["right"])
    assert torch.allclose(M, poses["middle"], atol=1e-12)
    assert torch.allclose(poses["left"], poses["middle"] @ rig.T_device_left, atol=1e-15)


def test_camera_axes_baseline_pitch_toe_out():
    rig = default_rig(64)
    L, R = rig.T_head_left, rig.T_head_right  # head frame: x forward, y up, z right
    assert torch.linalg.norm(L[:3, 3] - R[:3, 3]).item() == pytest.approx(0.08, abs=1e-12)
    assert (R[2, 3] - L[2, 3]).item() == pytest.approx(0.08, abs=1e-12)  # right camera on the right
    for T, side in ((L, -1.0), (R, 1.0)):
        axis = T[:3, 2]
        # 40 deg down, 10 deg outward (azimuth), no roll: the camera's x axis stays level
        assert math.degrees(math.asin(-axis[1].item())) == pytest.approx(40.0, abs=1e-9)
        assert math.degrees(math.atan2(side * axis[2].item(), axis[0].item())) == pytest.approx(
            10.0, abs=1e-9
        )
        assert T[1, 0].item() == pytest.approx(0.0, abs=1e-12)
    c, s = math.cos(math.radians(40.0)), math.sin(math.radians(40.0))
    assert float(L[:3, 2] @ R[:3, 2]) == pytest.approx(
        s * s + c * c * math.cos(math.radians(20.0)), abs=1e-12
    )
    # image x axis of M is the wearer's right, horizontal; image y points down
    M = rig.T_head_device
    assert torch.allclose(M[:3, 0], torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), atol=1e-12)
    assert M[1, 1].item() < 0


@given(st.floats(-math.pi, math.pi), st.floats(-0.5, 0.5))
def test_floor_frame_of_the_rig_is_forward_up_right(yaw, roll):
    """F from M: y_F up, z_F the wearer's right, x_F forward (DESIGN 4), for any yaw and roll."""
    rig = default_rig(32)
    T = _head_pose(yaw, 0.0, roll)
    F = frames.floor_frame(rig.poses(T)["middle"])
    head = T[:3, :3]
    right = head[:, 2] - head[1, 2] * torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    right = right / right.norm()
    assert torch.allclose(F[:3, 1], torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), atol=1e-9)
    assert torch.allclose(F[:3, 2], right, atol=1e-9)
    fwd = head[:, 0] - head[1, 0] * torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    assert float(F[:3, 0] @ fwd) > 0.9 * fwd.norm().item()
    assert F[1, 3].item() == pytest.approx(0.0, abs=1e-12)


@given(st.integers(0, 10_000))
def test_cameras_stay_outside_the_head_with_jitter(seed):
    rig = default_rig(32).jittered(torch.Generator().manual_seed(seed))
    for T in (rig.T_head_left, rig.T_head_right, rig.T_head_device):
        assert torch.linalg.norm(T[:3, 3]).item() > HEAD_RADIUS_MAX + 0.02
        assert bool(se3.is_rigid(T, 1e-9))


def test_jitter_is_small_and_deterministic():
    base = default_rig(64)
    a = base.jittered(torch.Generator().manual_seed(3))
    b = base.jittered(torch.Generator().manual_seed(3))
    c = base.jittered(torch.Generator().manual_seed(4))
    assert torch.equal(a.T_head_device, b.T_head_device) and torch.equal(
        a.camera_left.fx, b.camera_left.fx
    )
    assert not torch.equal(a.T_head_device, c.T_head_device)
    d = torch.linalg.inv(base.T_head_device) @ a.T_head_device
    assert d[:3, 3].norm().item() < 0.03
    assert torch.rad2deg(se3.geodesic_angle(d[:3, :3], torch.eye(3, dtype=d.dtype))).item() < 8.0
    assert abs(a.camera_left.fx.item() / base.camera_left.fx.item() - 1) < 0.03
    assert not torch.equal(a.camera_left.cx, a.camera_right.cx)  # each unit has its own calibration
    assert torch.equal(a.T_device_left, base.T_device_left)


@pytest.mark.parametrize("res", [64, (96, 64)])
def test_fisheye_image_circle(res):
    rig = default_rig(res)
    cam = rig.camera_left
    assert isinstance(cam, KannalaBrandt)
    assert cam.fov.item() == pytest.approx(math.radians(190.0), abs=1e-9)
    W, H = cam.width, cam.height
    mask = cam.valid_mask()
    assert mask.shape == (H, W)
    assert bool(mask[H // 2, W // 2]) and not bool(mask[0, 0]) and not bool(mask[-1, -1])
    share = mask.double().mean().item()
    assert share == pytest.approx(math.pi * min(W, H) ** 2 / 4 / (W * H), rel=0.08)
    # a point 94 deg off axis projects just inside the circle of radius min(W, H) / 2
    a = math.radians(94.0)
    uv, valid = cam.project(torch.tensor([[math.sin(a), 0.0, math.cos(a)]], dtype=torch.float64))
    assert bool(valid[0])
    r = (uv[0, 0] - cam.cx).item()
    assert 0.97 * min(W, H) / 2 < r < min(W, H) / 2
    _, valid = cam.project(
        torch.tensor([[1.0, 0.0, math.cos(math.radians(97.0))]], dtype=torch.float64)
    )
    assert not bool(valid[0])


def test_poses_batched_and_validation():
    rig = default_rig(32)
    T = torch.stack([_head_pose(0.1 * i) for i in range(5)])
    poses = rig.poses(T)
    assert poses["left"].shape == (5, 4, 4)
    assert bool(se3.is_rigid(poses["right"], 1e-12).all())
    assert rig.poses(T.float())["left"].dtype == torch.float32
    with pytest.raises(ValueError, match="T_world_head"):
        rig.poses(torch.eye(3, dtype=torch.float64))
    with pytest.raises(ValueError, match="T_head_device"):
        HeadsetRig(
            torch.eye(3), rig.T_device_left, rig.T_device_right, rig.camera_left, rig.camera_right
        )
    with pytest.raises(ValueError, match="max_angle"):
        HeadsetRig(
            rig.T_head_device,
            rig.T_device_left,
            rig.T_device_right,
            rig.camera_left,
            rig.camera_right,
            0.0,
        )
    small = rig.resized(16)
    assert small.camera_left.width == 16 and small.camera_right.height == 16


def test_float32_rig_ego_rig_and_gradients():
    rig32 = default_rig(32, dtype=torch.float32)
    assert rig32.camera_left.dtype == torch.float32 and rig32.T_head_device.dtype == torch.float32
    poses = rig32.poses(_head_pose(0.2).float())
    assert bool(se3.is_rigid(poses["left"], 1e-5))
    rig = default_rig(32)
    ego = rig.ego_rig()
    T_dev = rig.poses(_head_pose(0.3, 0.2))["middle"]
    left, right = ego.camera_poses(T_dev)
    assert torch.allclose(left, T_dev @ rig.T_device_left) and torch.allclose(
        right, T_dev @ rig.T_device_right
    )
    assert torch.allclose(ego.T_world_middle(T_dev), T_dev, atol=1e-12)  # the device frame is M
    # camera poses are differentiable in the head pose
    T = _head_pose(0.3, -0.2, 0.1).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: rig.poses(x)["left"], (T,))


def test_builders_match_their_parameters():
    left, right = device_extrinsics(0.1, math.radians(15.0), pitch=0.0)
    assert torch.allclose(left[:3, 3], torch.tensor([-0.05, 0.0, 0.0], dtype=torch.float64))
    assert math.degrees(math.atan2(-left[0, 2].item(), left[2, 2].item())) == pytest.approx(15.0)
    assert torch.allclose(right[:3, :3], left[:3, :3].T, atol=1e-15)
    T = head_to_device(0.2, 0.05, math.radians(30.0))
    assert torch.allclose(T[:3, 3], torch.tensor([0.2, -0.05, 0.0], dtype=torch.float64))
    assert math.degrees(math.asin(-T[1, 2].item())) == pytest.approx(30.0)


def test_real_body_head_camera_outside():
    """With the motion helper's posed body: the rig's cameras are outside the body everywhere."""
    from egogeom.synth.actor import Actor
    from egogeom.synth.body import Body
    from egogeom.synth.clips import load_clip
    from egogeom.synth.kinematics import HumanoidFK

    clip = load_clip("walk", fps=10.0, dtype=torch.float64)
    for scale in (0.85, 1.15):
        actor = Actor(scale=scale, girth=1.1)
        fk = HumanoidFK(actor, dtype=torch.float64)
        T_link = fk.link_transforms(clip)
        head = fk.head(clip, T_link)
        rig = default_rig(32)
        poses = rig.poses(head.T_world_head)
        body = Body(actor)
        for key in ("left", "right", "middle"):
            d = body.signed_distance(poses[key][:, None, :3, 3], T_link)
            assert float(d.min()) > 0.01, (scale, key, float(d.min()))
