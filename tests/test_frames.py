"""Tests of egogeom.frames: the middle frame M, the floor frame F, history alignment, EgoRig."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from torch.autograd import gradcheck

from egogeom import frames, se3
from egogeom.cameras import KannalaBrandt, Pinhole

D64 = torch.float64
UP = torch.tensor([0.0, 1.0, 0.0], dtype=D64)
FWD = torch.tensor([0.0, 0.0, 1.0], dtype=D64)


def rot(axis, deg) -> torch.Tensor:
    return torch.tensor(
        Rotation.from_rotvec(np.asarray(axis, float) * math.radians(deg)).as_matrix(), dtype=D64
    )


# Level head, body-facing rig as FRAME uses it for F: M's x axis forward, z down at the body.
R_LEVEL = torch.stack([FWD, torch.tensor([-1.0, 0, 0], dtype=D64), -UP], -1)


def head(yaw=0.0, pitch_down=0.0, roll=0.0, pos=(0.3, 1.6, -0.2)) -> torch.Tensor:
    """``T_world_middle`` of yawed about up, pitched down about its side axis, rolled about x_M."""
    R = rot([0, 1, 0], yaw) @ rot([1, 0, 0], pitch_down) @ R_LEVEL @ rot([1, 0, 0], roll)
    return se3.from_Rt(R, torch.tensor(pos, dtype=D64))


def heads(yaw, pitch_down, roll) -> torch.Tensor:
    """Vectorized :func:`head` at the origin for arrays of angles (degrees): ``(N, 4, 4)``."""

    def r(axis, deg):
        a = torch.as_tensor(np.radians(np.asarray(deg, float)), dtype=D64).reshape(-1, 1)
        return se3.exp_so3(a * torch.tensor(axis, dtype=D64))

    R = r([0, 1, 0], yaw) @ r([1, 0, 0], pitch_down) @ R_LEVEL @ r([1, 0, 0], roll)
    return se3.from_Rt(R, torch.zeros(3, dtype=D64))


def heading(yaw_deg: float) -> torch.Tensor:
    return torch.tensor(
        [math.sin(math.radians(yaw_deg)), 0.0, math.cos(math.radians(yaw_deg))], dtype=D64
    )


def reference_floor_relpose(T_world_middle: torch.Tensor, y_offset: float) -> torch.Tensor:
    """Independent re-derivation of the FRAME reference formula (y up, align z to x, y offset)."""
    z = T_world_middle[..., :3, 0].clone()
    z[..., 1] = 0
    z = z / z.norm(dim=-1, keepdim=True)
    y = UP.expand_as(z)
    x = torch.linalg.cross(y, z, dim=-1)
    t = T_world_middle[..., :3, 3].clone()
    t[..., 1] = 0
    F = se3.from_Rt(torch.stack([x, y, z], -1), t)
    rel = torch.linalg.inv(F) @ T_world_middle
    rel[..., 1, 3] += y_offset
    return rel


@st.composite
def poses(draw, n: int = 1) -> torch.Tensor:
    q = np.asarray(draw(st.lists(st.floats(-1, 1), min_size=4 * n, max_size=4 * n))).reshape(n, 4)
    q[np.linalg.norm(q, axis=1) < 1e-3] = [1, 0, 0, 0]
    R = torch.tensor(Rotation.from_quat(q).as_matrix(), dtype=D64)
    t = torch.tensor(
        draw(st.lists(st.floats(-3, 3), min_size=3 * n, max_size=3 * n)), dtype=D64
    ).reshape(n, 3)
    return se3.from_Rt(R, t)


def yaw_move(yaw_deg: float, shift: tuple[float, float, float]) -> torch.Tensor:
    """A world motion that keeps the floor: yaw about up and a horizontal translation."""
    return se3.from_Rt(rot([0, 1, 0], yaw_deg), torch.tensor([shift[0], 0.0, shift[2]], dtype=D64))


# --------------------------------------------------------------------------- M
@given(poses(2))
def test_middle_frame_equals_other_midpoint_forms(T):
    L, R = T[0], T[1]
    M = frames.middle_frame(L, R)
    assert se3.is_rigid(M, atol=1e-10)
    assert torch.allclose(M[:3, 3], 0.5 * (L[:3, 3] + R[:3, 3]), atol=1e-12)
    RL, RR = L[:3, :3], R[:3, :3]
    if float(se3.geodesic_angle(RL, RR)) > math.pi - 1e-4:
        return  # at a half turn the midpoint is not unique
    qL, qR = se3.matrix_to_quaternion(RL), se3.matrix_to_quaternion(RR)
    assert torch.allclose(M[:3, :3], se3.quaternion_to_matrix(se3.slerp(qL, qR, 0.5)), atol=1e-9)
    qsum = qL + torch.sign((qL * qR).sum()) * qR
    assert torch.allclose(M[:3, :3], se3.quaternion_to_matrix(qsum), atol=1e-9)
    assert torch.allclose(M[:3, :3], se3.rotation_average(torch.stack([RL, RR])), atol=1e-8)
    scipy_mean = Rotation.from_matrix(torch.stack([RL, RR]).numpy()).mean().as_matrix()
    assert torch.allclose(M[:3, :3], torch.tensor(scipy_mean), atol=1e-8)
    # symmetric, equal angles to both, left-equivariant
    assert torch.allclose(frames.middle_frame(R, L), M, atol=1e-9)
    assert abs(float(se3.geodesic_angle(M[:3, :3], RL) - se3.geodesic_angle(M[:3, :3], RR))) < 1e-9
    A = head(yaw=37.0, pitch_down=20.0)
    assert torch.allclose(frames.middle_frame(A @ L, A @ R), A @ M, atol=1e-9)


def test_middle_frame_of_identical_cameras_and_batching():
    T = head(pitch_down=30.0).expand(3, 4, 4)
    assert torch.allclose(frames.middle_frame(T, T), T, atol=1e-12)
    L = head(yaw=10.0)
    R = se3.from_Rt(
        torch.tensor(Rotation.random(5, random_state=0).as_matrix()), torch.zeros(5, 3, dtype=D64)
    )
    assert frames.middle_frame(L, R).shape == (5, 4, 4)


def test_middle_frame_gradcheck():
    g = torch.Generator().manual_seed(0)
    vL = torch.randn(3, 3, generator=g, dtype=D64, requires_grad=True)
    vR = (vL.detach() + 0.3 * torch.randn(3, 3, generator=g, dtype=D64)).requires_grad_()
    tL = torch.randn(3, 3, generator=g, dtype=D64, requires_grad=True)

    def f(vL, vR, tL):
        L = se3.from_Rt(se3.exp_so3(vL), tL)
        R = se3.from_Rt(se3.exp_so3(vR), tL.flip(0))
        return frames.middle_frame(L, R, check=False)

    assert gradcheck(f, (vL, vR, tL))
    # identical rotations: log at the identity
    assert gradcheck(lambda a, b: f(a, b, tL.detach()), (vL, vL.detach().clone().requires_grad_()))
    # straight on matrices (off-manifold perturbations of the entries)
    L = se3.from_Rt(se3.exp_so3(vL.detach()), tL.detach()).requires_grad_()
    R = se3.from_Rt(se3.exp_so3(vR.detach()), tL.detach()).requires_grad_()
    assert gradcheck(lambda a, b: frames.middle_frame(a, b, check=False), (L, R))


# --------------------------------------------------------------------------- F: exact cases
@pytest.mark.parametrize(
    "yaw,pitch,roll,expected_yaw",
    [
        (0.0, 0.0, 0.0, 0.0),  # level
        (0.0, 35.0, 0.0, 0.0),  # pitched down
        (0.0, -50.0, 0.0, 0.0),  # pitched up
        (0.0, 0.0, 30.0, 0.0),  # rolled about x_M: x_M unchanged
        (0.0, 40.0, -25.0, 0.0),
        (63.0, 0.0, 0.0, 63.0),  # yawed
        (-120.0, 20.0, 10.0, -120.0),
        (0.0, 90.0, 0.0, 0.0),  # looking straight down: fallback heading, exactly forward
        (0.0, -90.0, 0.0, 0.0),  # looking straight up
        (45.0, 90.0, 0.0, 45.0),
        (-30.0, -90.0, 0.0, -30.0),
        (0.0, 85.0, 0.0, 0.0),  # inside the cone, pure pitch: blend agrees exactly
        (0.0, 130.0, 0.0, 180.0),  # pitched past vertical: x_M points backwards
    ],
)
def test_floor_frame_constructed_cases(yaw, pitch, roll, expected_yaw):
    T = head(yaw, pitch, roll)
    F = frames.floor_frame(T)
    z = heading(expected_yaw)
    assert torch.allclose(F[:3, 2], z, atol=1e-12)
    assert torch.allclose(F[:3, 1], UP, atol=1e-15)
    assert torch.allclose(F[:3, 0], torch.linalg.cross(UP, z), atol=1e-12)
    assert torch.allclose(F[:3, 3], torch.tensor([0.3, 0.0, -0.2], dtype=D64), atol=1e-15)
    assert se3.is_rigid(F, atol=1e-12)
    # heights in F are the world heights
    p = torch.tensor([[0.1, 0.7, 0.4]], dtype=D64)
    assert torch.allclose(se3.transform_points(se3.inverse(F), p)[0, 1], p[0, 1], atol=1e-12)


@given(poses(8), st.floats(-1.0, 1.0))
def test_floor_frame_matches_frame_reference_formula(T, y_offset):
    x = T[:, :3, 0]
    outside = (x - (x @ UP)[:, None] * UP).norm(dim=-1) >= math.sin(math.radians(10.0))
    T = T[outside]
    rel = se3.inverse(frames.floor_frame(T, offset=y_offset)) @ T
    assert torch.allclose(rel, reference_floor_relpose(T, y_offset), atol=1e-9)


def test_floor_height_and_offset():
    T = head(pitch_down=20.0, pos=(1.0, 1.7, 2.0))
    F = frames.floor_frame(T, floor_height=0.05)
    assert torch.allclose(F[:3, 3], torch.tensor([1.0, 0.05, 2.0], dtype=D64))
    # offset is added to F's y coordinates (reference y_offset = -0.75 -> origin 0.75 m up)
    F = frames.floor_frame(T, offset=-0.75)
    assert torch.allclose(F[:3, 3], torch.tensor([1.0, 0.75, 2.0], dtype=D64))
    T_floor_middle = se3.inverse(F) @ T
    assert abs(float(T_floor_middle[1, 3]) - (1.7 - 0.75)) < 1e-12
    # batched floor heights
    Fb = frames.floor_frame(
        T.expand(3, 4, 4), floor_height=torch.tensor([0.0, 0.1, -0.2], dtype=D64)
    )
    assert torch.allclose(Fb[:, 1, 3], torch.tensor([0.0, 0.1, -0.2], dtype=D64))


def test_up_conventions_z_up_world_and_vectors():
    # Mapping the y-up world into a z-up world (y -> z) maps F the same way: F keeps y_F = up.
    C = se3.from_Rt(rot([1, 0, 0], 90.0), torch.zeros(3, dtype=D64))
    assert torch.allclose(C[:3, :3] @ UP, torch.tensor([0.0, 0, 1], dtype=D64), atol=1e-15)
    for args in [(10.0, 30.0, 5.0), (0.0, 90.0, 0.0), (-70.0, 88.0, 40.0)]:
        T = head(*args)
        Fy = frames.floor_frame(T)
        Fz = frames.floor_frame(C @ T, up="z")
        assert torch.allclose(Fz, C @ Fy, atol=1e-12)
        assert torch.allclose(Fz[:3, 1], torch.tensor([0.0, 0, 1], dtype=D64), atol=1e-15)
        assert torch.allclose(frames.floor_frame(C @ T, up=(0.0, 0.0, 2.0)), Fz, atol=1e-12)
    # "-y": the floor frame of an upside-down world
    flip = se3.from_Rt(rot([0, 0, 1], 180.0), torch.zeros(3, dtype=D64))
    T = head(20.0, 10.0, 0.0)
    assert torch.allclose(
        frames.floor_frame(flip @ T, up="-y"), flip @ frames.floor_frame(T), atol=1e-12
    )
    with pytest.raises(ValueError, match="up"):
        frames.floor_frame(T, up="w")
    with pytest.raises(ValueError, match="up"):
        frames.floor_frame(T, up=(0.0, 0.0, 0.0))


# --------------------------------------------------------------------------- F: invariances
@given(
    poses(4), st.floats(-180, 180), st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5))
)
def test_floor_frame_yaw_translation_equivariance(T, yaw, shift):
    A = yaw_move(yaw, shift)
    assert torch.allclose(frames.floor_frame(A @ T), A @ frames.floor_frame(T), atol=1e-9)
    # moving the head vertically does not move F
    lift = se3.from_Rt(torch.eye(3, dtype=D64), torch.tensor([0.0, shift[1], 0.0], dtype=D64))
    assert torch.allclose(frames.floor_frame(lift @ T), frames.floor_frame(T), atol=1e-9)


@given(poses(3), st.floats(-180, 180), st.lists(st.floats(-1, 1), min_size=3, max_size=3))
def test_floor_frame_equivariance_for_any_up(T, yaw, upv):
    u = torch.tensor(upv, dtype=D64)
    if float(u.norm()) < 0.1:
        u = UP
    u = u / u.norm()
    A = se3.from_Rt(
        torch.tensor(Rotation.from_rotvec(u.numpy() * math.radians(yaw)).as_matrix()),
        torch.zeros(3, dtype=D64),
    )
    F = frames.floor_frame(T, up=u)
    assert torch.allclose(frames.floor_frame(A @ T, up=u), A @ F, atol=1e-9)
    assert torch.allclose(F[:, :3, 1], u.expand(3, 3), atol=1e-12)
    assert se3.is_rigid(F, atol=1e-9).all()
    assert torch.allclose(F[:, :3, 3] @ u, torch.zeros(3, dtype=D64), atol=1e-12)


# --------------------------------------------------------------------------- F: degenerate heading
def _z_axis_path(Ts: torch.Tensor) -> torch.Tensor:
    return frames.floor_frame(Ts)[:, :3, 2]


@pytest.mark.parametrize("yaw", [0.0, 70.0])
@pytest.mark.parametrize("roll", [-30.0, 0.0, 12.0, 30.0])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_floor_frame_continuous_when_looking_straight_down_or_up(yaw, roll, sign):
    # Dense pitch path from level to straight down (or up), through the whole blending cone.
    step = 0.01
    angles = np.arange(0.0, 90.0 + step / 2, step) * sign
    Ts = heads(np.full_like(angles, yaw), angles, np.full_like(angles, roll))
    assert torch.allclose(Ts[-1, :3, :3], head(yaw, angles[-1], roll)[:3, :3], atol=1e-12)
    z = _z_axis_path(Ts)
    jumps = (z[1:] - z[:-1]).norm(dim=-1)
    assert float(jumps.max()) < 60.0 * math.radians(step)  # Lipschitz, no jump
    assert torch.isfinite(z).all()
    # exact outside the cone, and the fallback at the pole
    assert torch.allclose(
        z[angles * sign < 79.9],
        heading(yaw).expand(int((angles * sign < 79.9).sum()), 3),
        atol=1e-12,
    )


def test_floor_frame_continuous_spinning_at_the_pole():
    # Looking straight down and turning about the vertical: F turns with the head, smoothly.
    yaws = np.arange(-180.0, 180.0, 0.05)
    Ts = heads(yaws, np.full_like(yaws, 90.0), np.zeros_like(yaws))
    z = _z_axis_path(Ts)
    expected = torch.stack([heading(y) for y in yaws])
    assert torch.allclose(z, expected, atol=1e-12)


@given(
    st.floats(0.0, 15.0),  # tilt of x_M from the vertical
    st.floats(-180, 180),  # direction of the tilt
    st.floats(-180, 180),  # twist about x_M
    st.booleans(),
    st.lists(st.floats(-1, 1), min_size=3, max_size=3),
)
def test_floor_frame_lipschitz_near_the_pole(tilt, azimuth, twist, down, dv):
    # Any pose near the degenerate heading whose z axis is at or below the horizon (the rig looks
    # at or below the horizon): a small rotation moves F a little.
    pole = -UP if down else UP
    Rx = rot([0, 1, 0], azimuth) @ rot([1, 0, 0], tilt)  # tilts +y by `tilt` toward -z, then turns
    x = Rx @ UP * (1.0 if not down else -1.0)
    ref = FWD - (FWD @ x) * x
    ref = ref / ref.norm()
    R = torch.stack([x, torch.linalg.cross(ref, x), ref], -1) @ rot([1, 0, 0], twist)
    assert abs(float(R[:, 0] @ pole)) > math.cos(math.radians(15.0)) - 1e-9
    if float(R[:, 2] @ UP) > 0:
        R = R @ rot([1, 0, 0], 180.0)  # rotate about x_M to put z_M at or below the horizon
    T = se3.from_Rt(R, torch.zeros(3, dtype=D64))
    d = torch.tensor(dv, dtype=D64)
    d = 1e-5 * d / max(float(d.norm()), 1e-3)
    T2 = se3.from_Rt(R @ se3.exp_so3(d), torch.zeros(3, dtype=D64))
    move = float((frames.floor_frame(T2)[:3, :3] - frames.floor_frame(T)[:3, :3]).norm())
    assert move <= 100.0 * float(d.norm()) + 1e-12


def test_floor_frame_finite_at_the_singular_set_with_finite_gradients():
    # Pure pitch past the vertical: the heading must flip from forward to backward inside the cone
    # (by left-right symmetry it passes through the singular set). Values stay unit and finite.
    angles = np.arange(80.0, 100.5, 0.01)
    Ts = heads(np.zeros_like(angles), angles, np.zeros_like(angles)).requires_grad_()
    F = frames.floor_frame(Ts, check=False)
    assert torch.isfinite(F).all()
    assert torch.allclose(F[:, :3, 2].norm(dim=-1), torch.ones(len(angles), dtype=D64), atol=1e-12)
    (g,) = torch.autograd.grad(F.square().sum(), Ts)
    assert torch.isfinite(g).all()
    assert torch.allclose(F[-1, :3, 2], -FWD, atol=1e-6)  # beyond the cone: exact backward heading


def test_floor_frame_gradcheck_everywhere():
    def f(v, t):
        return frames.floor_frame(se3.from_Rt(se3.exp_so3(v), t), offset=0.3, check=False)

    g = torch.Generator().manual_seed(3)
    t = torch.randn(4, 3, generator=g, dtype=D64, requires_grad=True)
    v = torch.randn(4, 3, generator=g, dtype=D64, requires_grad=True)
    assert gradcheck(f, (v, t))  # generic poses (exact branch)
    for pitch, roll in [(90.0, 0.0), (-90.0, 17.0), (86.0, 5.0), (95.0, 30.0), (-84.0, -20.0)]:
        T = head(25.0, pitch, roll).requires_grad_()  # at the pole and inside the cone
        assert gradcheck(lambda T: frames.floor_frame(T, check=False), (T,))


def test_floor_frame_float32():
    T = head(30.0, 89.0, 10.0).float()
    F = frames.floor_frame(T)
    assert F.dtype == torch.float32
    assert torch.allclose(F, frames.floor_frame(T.double()).float(), atol=1e-5)


def test_floor_frame_rejects_bad_input():
    T = head()
    with pytest.raises(ValueError, match="T_world_middle: expected rigid"):
        frames.floor_frame(2.0 * T)
    bad = T.clone()
    bad[0, 3] = float("nan")
    with pytest.raises(ValueError, match="T_world_middle: contains NaN"):
        frames.floor_frame(bad)
    with pytest.raises(ValueError, match=r"T_world_middle: expected shape \(\.\.\., 4, 4\)"):
        frames.floor_frame(T[:3])


# --------------------------------------------------------------------------- history alignment
def _rig_extrinsics() -> torch.Tensor:
    """``(2, 4, 4)`` T_device_cam: cameras 4 cm either side of M along y_M, turned +-10 deg."""
    left = se3.from_Rt(rot([0, 1, 0], 10.0), torch.tensor([0.0, 0.04, 0.0], dtype=D64))
    right = se3.from_Rt(rot([0, 1, 0], -10.0), torch.tensor([0.0, -0.04, 0.0], dtype=D64))
    return torch.stack([left, right])


def _trajectory(B: int, T: int, seed: int) -> torch.Tensor:
    g = np.random.default_rng(seed)
    out = []
    for _ in range(B):
        yaw0 = g.uniform(-180, 180)
        out.append(
            torch.stack(
                [
                    head(
                        yaw0 + 3 * s,
                        g.uniform(-20, 60),
                        g.uniform(-10, 10),
                        (0.1 * s, 1.6 + g.normal() * 0.02, 0.05 * s),
                    )
                    for s in range(T)
                ]
            )
        )
    return torch.stack(out)


def test_align_to_latest_floor_matches_definition():
    B, T, V, J = 2, 5, 2, 4
    T_wd = _trajectory(B, T, 0)
    T_dc = _rig_extrinsics()
    pts = torch.randn(B, T, V, J, 3, dtype=D64)
    out = frames.align_to_latest_floor(pts, T_wd, T_dc, offset=-0.75)
    assert out.points.shape == (B, T, V, J, 3)
    assert out.T_floor_cam.shape == (B, T, V, 4, 4)
    assert out.T_world_floor.shape == (B, 4, 4)
    for b in range(B):
        M = frames.middle_frame(T_wd[b, -1] @ T_dc[0], T_wd[b, -1] @ T_dc[1])
        F = frames.floor_frame(M, offset=-0.75)
        assert torch.allclose(out.T_world_floor[b], F, atol=1e-12)
        for s in range(T):
            for v in range(V):
                T_fc = torch.linalg.inv(F) @ T_wd[b, s] @ T_dc[v]
                assert torch.allclose(out.T_floor_cam[b, s, v], T_fc, atol=1e-10)
                assert torch.allclose(
                    out.points[b, s, v], se3.transform_points(T_fc, pts[b, s, v]), atol=1e-10
                )
    # per-batch extrinsics give the same result
    out2 = frames.align_to_latest_floor(pts, T_wd, T_dc.expand(B, V, 4, 4), offset=-0.75)
    assert torch.allclose(out2.points, out.points, atol=1e-12)


@given(
    st.floats(-180, 180),
    st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10)),
    st.integers(0, 100),
)
def test_align_history_invariant_to_world_yaw_and_translation(yaw, shift, seed):
    T_wd = _trajectory(2, 4, seed)
    pts = torch.randn(2, 4, 2, 3, 3, generator=torch.Generator().manual_seed(seed), dtype=D64)
    T_dc = _rig_extrinsics()
    A = yaw_move(yaw, shift)
    a = frames.align_to_latest_floor(pts, T_wd, T_dc)
    b = frames.align_to_latest_floor(pts, A @ T_wd, T_dc)
    assert torch.allclose(a.points, b.points, atol=1e-9)
    assert torch.allclose(a.T_floor_cam, b.T_floor_cam, atol=1e-9)
    assert torch.allclose(b.T_world_floor, A @ a.T_world_floor, atol=1e-9)


def test_static_world_points_align_to_one_place():
    # A point fixed in the world, seen from every step and view, lands on one F position.
    T_wd = _trajectory(1, 6, 5)
    T_dc = _rig_extrinsics()
    P = torch.tensor([[0.2, 0.9, 0.5], [0.0, 0.0, 0.3]], dtype=D64)
    T_wc = T_wd[:, :, None] @ T_dc
    pts = se3.transform_points(se3.inverse(T_wc), P)  # (1, 6, 2, 2, 3)
    out = frames.align_to_latest_floor(pts, T_wd, T_dc, T_device_middle=torch.eye(4, dtype=D64))
    expected = se3.transform_points(se3.inverse(out.T_world_floor), P)
    assert torch.allclose(out.points, expected[:, None, None].expand_as(out.points), atol=1e-10)
    # with the device frame as M, F comes from the latest device pose
    assert torch.allclose(out.T_world_floor, frames.floor_frame(T_wd[:, -1]), atol=1e-12)


def test_align_history_errors_and_gradients():
    T_wd = _trajectory(1, 3, 1)
    T_dc = _rig_extrinsics()
    pts = torch.randn(1, 3, 2, 4, 3, dtype=D64)
    with pytest.raises(ValueError, match=r"T_world_device: expected shape \(\.\.\., T=3"):
        frames.align_to_latest_floor(pts, T_wd[:, :2], T_dc)
    with pytest.raises(ValueError, match=r"T_device_cams: expected shape \(\.\.\., V=2"):
        frames.align_to_latest_floor(pts, T_wd, T_dc[:1])
    with pytest.raises(ValueError, match="T_device_middle: required when V != 2"):
        frames.align_to_latest_floor(pts[:, :, :1], T_wd, T_dc[:1])
    bad = pts.clone()
    bad[0, 0, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="points_cam: contains NaN"):
        frames.align_to_latest_floor(bad, T_wd, T_dc)
    with pytest.raises(ValueError, match="T_world_device: expected rigid"):
        frames.align_to_latest_floor(pts, T_wd * 1.5, T_dc)
    with pytest.raises(ValueError, match=r"points_cam: expected shape"):
        frames.align_to_latest_floor(pts[..., :2], T_wd, T_dc)
    p = pts[:, :, :, :2].clone().requires_grad_()
    assert gradcheck(
        lambda p: frames.align_to_latest_floor(p, T_wd, T_dc, check=False).points, (p,)
    )
    v = torch.randn(3, 3, dtype=D64, requires_grad=True)
    t = torch.randn(3, 3, dtype=D64)

    def f(v):
        return frames.align_to_latest_floor(
            pts, se3.from_Rt(se3.exp_so3(v), t)[None], T_dc, check=False
        ).points

    assert gradcheck(f, (v,))


# --------------------------------------------------------------------------- EgoRig
def _rig(**kw) -> frames.EgoRig:
    T_dc = _rig_extrinsics()
    cams = (
        Pinhole(200.0, 200.0, 128.0, 128.0, width=256, height=256),
        Pinhole(210.0, 205.0, 127.0, 129.0, width=256, height=256),
    )
    return frames.EgoRig(T_dc[0], T_dc[1], cams, **kw)


def test_egorig_methods_equal_pure_functions():
    rig = _rig(offset=-0.75)
    T_wd = _trajectory(2, 3, 2)
    left, right = rig.camera_poses(T_wd)
    assert torch.allclose(left, T_wd @ rig.T_device_left)
    M = rig.T_world_middle(T_wd)
    assert torch.allclose(M, frames.middle_frame(left, right), atol=1e-12)
    assert torch.allclose(M, T_wd @ rig.T_device_middle, atol=1e-12)
    F = rig.T_world_floor(T_wd)
    assert torch.allclose(F, frames.floor_frame(M, offset=-0.75), atol=1e-12)
    T_fc = rig.T_floor_camera(T_wd)
    assert T_fc.shape == (2, 3, 2, 4, 4)
    assert torch.allclose(T_fc[..., 0, :, :], se3.inverse(F) @ left, atol=1e-12)
    pts = torch.randn(2, 3, 2, 5, 3, dtype=D64)
    h = rig.align_history(pts, T_wd)
    ref = frames.align_to_latest_floor(pts, T_wd, rig.T_device_cams, offset=-0.75)
    assert torch.allclose(h.points, ref.points)
    assert torch.allclose(h.T_floor_cam[:, -1], T_fc[:, -1], atol=1e-12)


def test_egorig_validation():
    T_dc = _rig_extrinsics()
    with pytest.raises(ValueError, match="EgoRig.T_device_left: expected rigid"):
        frames.EgoRig(T_dc[0] * 2, T_dc[1])
    nan = T_dc[1].clone()
    nan[0, 0] = float("nan")
    with pytest.raises(ValueError, match="EgoRig.T_device_right: contains NaN"):
        frames.EgoRig(T_dc[0], nan)
    with pytest.raises(TypeError, match="EgoRig.cameras"):
        frames.EgoRig(T_dc[0], T_dc[1], cameras=("a", "b"))
    with pytest.raises(ValueError, match="up"):
        frames.EgoRig(T_dc[0], T_dc[1], up="q")
    with pytest.raises(ValueError, match="EgoRig.offset"):
        frames.EgoRig(T_dc[0], T_dc[1], offset=float("nan"))
    rig = frames.EgoRig(T_dc[0], T_dc[1])
    with pytest.raises(ValueError, match="T_world_device: expected rigid"):
        rig.T_world_floor(torch.zeros(4, 4, dtype=D64))
    with pytest.raises(dataclasses.FrozenInstanceError):
        rig.offset = 1.0  # type: ignore[misc]


def test_egorig_dict_round_trip():
    rig = _rig(up=(0.0, 0.0, 1.0), floor_height=0.1, offset=-0.5)
    data = json.loads(json.dumps(rig.to_dict()))
    back = frames.EgoRig.from_dict(data, dtype=D64)
    assert torch.allclose(back.T_device_left, rig.T_device_left)
    assert torch.allclose(back.T_device_right, rig.T_device_right)
    assert back.up == rig.up and back.floor_height == 0.1 and back.offset == -0.5
    assert back.cameras is not None and torch.allclose(
        back.cameras[1].fx, rig.cameras[1].fx.double()
    )
    T_wd = _trajectory(1, 1, 3)[0, 0]
    assert torch.allclose(back.T_world_floor(T_wd), rig.T_world_floor(T_wd), atol=1e-12)
    plain = frames.EgoRig.from_dict(frames.EgoRig(rig.T_device_left, rig.T_device_right).to_dict())
    assert plain.cameras is None and plain.up == "y"


def test_egorig_from_meta_takes_the_device_frame_as_m(tmp_path):
    from egogeom.io import read_sequence_meta
    from egogeom.io.writer import write_sequence_meta

    T_dc = _rig_extrinsics()
    # an asymmetric rig: M (the device frame) is not the cameras' midpoint
    T_dc[1, :3, 3] += torch.tensor([0.0, 0.0, 0.01], dtype=D64)
    cam = KannalaBrandt.from_K_d(
        torch.tensor([[300.0, 0, 320], [0, 300, 240], [0, 0, 1]], dtype=D64),
        torch.tensor([0.01, -0.002, 0.0, 0.0], dtype=D64),
        640,
        480,
    )
    write_sequence_meta(tmp_path, "actor01_seq1", (cam, cam), (T_dc[0], T_dc[1]), [[None, 0]])
    meta = read_sequence_meta(tmp_path, "actor01_seq1")
    rig = frames.EgoRig.from_meta(meta, dtype=D64, offset=-0.75)
    assert rig.device_is_middle and rig.offset == -0.75
    assert isinstance(rig.cameras[0], KannalaBrandt)
    assert abs(float(rig.cameras[0].fx) - 300.0) < 1e-9
    assert torch.allclose(rig.T_device_left, T_dc[0], atol=1e-6)
    T_wd = _trajectory(2, 3, 5)
    # what the models call M and F: the tracked device pose and its floor frame
    torch.testing.assert_close(rig.T_world_middle(T_wd), T_wd)
    torch.testing.assert_close(rig.T_world_floor(T_wd), frames.floor_frame(T_wd, offset=-0.75))
    midpoint = dataclasses.replace(rig, device_is_middle=False)
    assert (midpoint.T_world_middle(T_wd) - T_wd).abs().max() > 1e-3
    back = frames.EgoRig.from_dict(rig.to_dict(), dtype=D64)
    assert back.device_is_middle
    no_cams = frames.EgoRig.from_meta(meta, cameras=False)
    assert no_cams.cameras is None
    with pytest.raises(ValueError, match="T_middle_cam lacks"):
        frames.EgoRig.from_meta(dataclasses.replace(meta, T_middle_cam={}))


def test_worked_example_in_docs():
    # docs/frames.md, "Worked example": keep the printed numbers true.
    T_wd = se3.from_Rt(
        rot([0, 1, 0], 30.0) @ rot([1, 0, 0], 25.0) @ R_LEVEL,
        torch.tensor([1.0, 1.6, 2.0], dtype=D64),
    )
    left = se3.from_Rt(rot([1, 0, 0], 15.0), torch.tensor([0.0, -0.04, 0.0], dtype=D64))
    right = se3.from_Rt(rot([1, 0, 0], -15.0), torch.tensor([0.0, 0.04, 0.0], dtype=D64))
    rig = frames.EgoRig(left, right)
    F = rig.T_world_floor(T_wd)
    expected_F = [
        [0.8660, 0.0, 0.5, 1.0],
        [0.0, 1.0, 0.0, 0.0],
        [-0.5, 0.0, 0.8660, 2.0],
        [0, 0, 0, 1],
    ]
    assert torch.allclose(F, torch.tensor(expected_F, dtype=D64), atol=1e-4)
    assert torch.allclose(
        rig.T_world_middle(T_wd)[:3, 0],
        torch.tensor([0.4532, -0.4226, 0.7849], dtype=D64),
        atol=1e-4,
    )
    p = torch.tensor([[0.0, 0.0, 1.0]], dtype=D64)
    got = se3.transform_points(rig.T_floor_camera(T_wd)[0], p)
    assert torch.allclose(got, torch.tensor([[0.2988, 0.7246, -0.4082]], dtype=D64), atol=1e-4)
    shifted = frames.EgoRig(left, right, offset=-0.75).T_floor_camera(T_wd)[0]
    assert torch.allclose(
        se3.transform_points(shifted, p),
        torch.tensor([[0.2988, -0.0254, -0.4082]], dtype=D64),
        atol=1e-4,
    )
