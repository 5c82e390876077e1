"""Tests of egogeom.frames.rig_frame: the L/M/F frame a model works in, from the tracked pose."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.autograd import gradcheck

from egogeom import frames, se3

D64 = torch.float64


def _pose(aa, t) -> torch.Tensor:
    return se3.from_Rt(se3.exp_so3(torch.tensor(aa, dtype=D64)), torch.tensor(t, dtype=D64))


def _rig() -> torch.Tensor:
    """``(2, 4, 4)`` T_middle_cam: cameras 4 cm either side, toed in, pitched down."""
    left = _pose([0.25, 0.15, 0.0], [-0.04, 0.0, 0.0])
    right = _pose([0.25, -0.15, 0.0], [0.04, 0.0, 0.0])
    return torch.stack([left, right])


# a head pose: rotation vector and position (y up, head 1.2-1.9 m above the floor)
angles = st.floats(-2.5, 2.5)
poses = st.tuples(
    st.tuples(angles, angles, angles),
    st.tuples(st.floats(-3, 3), st.floats(1.2, 1.9), st.floats(-3, 3)),
)


def test_each_frame_and_its_conditioning_pose():
    T_wm = torch.stack([_pose([0.1, 0.7, -0.2], [0.5, 1.6, -1.0]), _pose([0.3, 0, 0], [0, 1.7, 0])])
    T_ml = _rig()[0].expand(2, 4, 4)
    T_wl = T_wm @ T_ml
    T_wf = frames.floor_frame(T_wm)
    T_FL, cond_F = frames.T_frame_left("F", T_wm, T_ml)
    torch.testing.assert_close(T_FL, se3.inverse(T_wf) @ T_wl)
    torch.testing.assert_close(cond_F, T_FL)
    # the camera's y in F is its height above the floor (floor at y = 0, up = y)
    torch.testing.assert_close(T_FL[:, 1, 3], T_wl[:, 1, 3])
    T_LL, cond_L = frames.T_frame_left("L", T_wm, T_ml)
    torch.testing.assert_close(T_LL, torch.eye(4, dtype=D64).expand(2, 4, 4))
    torch.testing.assert_close(cond_L, se3.inverse(T_FL))
    T_ML, cond_M = frames.T_frame_left("M", T_wm, T_ml)
    torch.testing.assert_close(T_ML, T_ml)
    torch.testing.assert_close(cond_M, se3.inverse(se3.inverse(T_wf) @ T_wm))
    torch.testing.assert_close(frames.tracked_left(T_wm, T_ml), T_wl)


def test_bad_frame_names_are_refused():
    T = torch.eye(4, dtype=D64)
    with pytest.raises(ValueError, match="frame: expected one of"):
        frames.T_frame_left("R", T, T)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="mode: expected one of"):
        frames.check_rig_frame("mode", "LR")
    assert frames.check_rig_frame("mode", "LR", ("LR", *frames.RIG_FRAMES)) == "LR"
    assert frames.RIG_FRAMES == ("L", "M", "F")
    with pytest.raises(ValueError, match="T_middle_left"):
        frames.tracked_left(T, torch.eye(3, dtype=D64))


@settings(deadline=None, max_examples=40)
@given(poses, st.floats(-math.pi, math.pi), st.floats(-2, 2), st.floats(-2, 2))
def test_floor_frame_ignores_yaw_and_horizontal_moves_of_the_world(pose, yaw, dx, dz):
    T_wm = _pose(*pose)
    T_ml = _rig()[0]
    G = _pose([0.0, yaw, 0.0], [dx, 0.0, dz])  # keeps the floor plane and up
    T_FL, _ = frames.T_frame_left("F", T_wm, T_ml)
    T_FL_moved, _ = frames.T_frame_left("F", G @ T_wm, T_ml)
    torch.testing.assert_close(T_FL_moved, T_FL, atol=1e-9, rtol=0)


@settings(deadline=None, max_examples=40)
@given(poses, st.sampled_from(frames.RIG_FRAMES))
def test_transforms_are_rigid_and_round_trip(pose, frame):
    T_wm = _pose(*pose)
    T_ml = _rig()[0]
    T_XL, cond = frames.T_frame_left(frame, T_wm, T_ml)
    for T in (T_XL, cond):
        R = T[:3, :3]
        torch.testing.assert_close(R.T @ R, torch.eye(3, dtype=D64), atol=1e-10, rtol=0)
        assert abs(float(torch.linalg.det(R)) - 1.0) < 1e-10
    p = torch.tensor([[0.1, 0.5, 0.3], [-0.2, 1.1, 0.4]], dtype=D64)
    back = se3.transform_points(se3.inverse(T_XL), se3.transform_points(T_XL, p))
    torch.testing.assert_close(back, p, atol=1e-12, rtol=0)


@settings(deadline=None, max_examples=25)
@given(poses, st.sampled_from(frames.RIG_FRAMES))
def test_frame_to_views_maps_points_in_x_to_each_camera(pose, frame):
    T_wm = _pose(*pose)
    T_mc = _rig()
    T_XL, _ = frames.T_frame_left(frame, T_wm, T_mc[0])
    T_cam_X = frames.frame_to_views(T_XL, T_mc)
    assert T_cam_X.shape == (2, 4, 4)
    torch.testing.assert_close(T_cam_X[0] @ T_XL, torch.eye(4, dtype=D64), atol=1e-12, rtol=0)
    # independently: X -> world -> right camera
    T_wX = T_wm @ T_mc[0] @ se3.inverse(T_XL)
    ref = se3.inverse(T_wm @ T_mc[1]) @ T_wX
    torch.testing.assert_close(T_cam_X[1], ref, atol=1e-12, rtol=0)


def test_gradients_through_the_floor_frame():
    T_ml = _rig()[0]
    t = torch.tensor([0.3, 1.6, -0.2], dtype=D64)

    def f(v):
        T_XL, cond = frames.T_frame_left("F", se3.from_Rt(se3.exp_so3(v), t), T_ml)
        return T_XL, cond

    assert gradcheck(f, (torch.tensor([0.2, 0.9, -0.3], dtype=D64, requires_grad=True),))
