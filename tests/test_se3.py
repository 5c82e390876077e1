"""Property tests of egogeom.se3 against scipy.spatial.transform.Rotation as the reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp
from torch.autograd import gradcheck

from egogeom import se3

D64 = torch.float64


# --------------------------------------------------------------------------- strategies
def _unit(v: list[float]) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(a)
    return a / n if n > 1e-3 else np.array([0.0, 0.0, 1.0])


axes = st.lists(st.floats(-1, 1), min_size=3, max_size=3).map(_unit)
general_angles = st.floats(0.0, math.pi)
tiny_angles = st.floats(0.0, 1e-6)
angles = st.one_of(general_angles, tiny_angles, tiny_angles.map(lambda a: math.pi - a))


@st.composite
def rotvecs(draw, angle=angles):
    return draw(axes) * draw(angle)


@st.composite
def rotations(draw, n: int = 1, angle=angles) -> torch.Tensor:
    """``(n, 3, 3)`` float64 rotations, with angles near 0 and pi well represented."""
    vs = np.stack([draw(rotvecs(angle)) for _ in range(n)])
    return torch.tensor(Rotation.from_rotvec(vs).as_matrix(), dtype=D64)


@st.composite
def transforms(draw, n: int = 1) -> torch.Tensor:
    R = draw(rotations(n))
    t = torch.tensor(
        draw(st.lists(st.floats(-5, 5), min_size=3 * n, max_size=3 * n)), dtype=D64
    ).reshape(n, 3)
    return se3.from_Rt(R, t)


def _points(seed: int, n: int = 7) -> torch.Tensor:
    return torch.randn(n, 3, generator=torch.Generator().manual_seed(seed), dtype=D64)


def _rot_dist(A: torch.Tensor, B: torch.Tensor) -> float:
    return float((A - B).abs().max())


# --------------------------------------------------------------------------- SE(3) basics
@given(transforms(3))
def test_inverse_compose_is_identity(T):
    eye = torch.eye(4, dtype=D64)
    assert torch.allclose(se3.compose(T, se3.inverse(T)), eye.expand(3, 4, 4), atol=1e-12)
    assert torch.allclose(se3.compose(se3.inverse(T), T), eye.expand(3, 4, 4), atol=1e-12)
    assert torch.allclose(se3.inverse(T), torch.linalg.inv(T), atol=1e-10)


@given(transforms(3), st.integers(0, 1000))
def test_transform_associativity(T, seed):
    A, B, C = T[0], T[1], T[2]
    p = _points(seed)
    lhs = se3.transform_points(se3.compose(A, B, C), p)
    rhs = se3.transform_points(A, se3.transform_points(B, se3.transform_points(C, p)))
    assert torch.allclose(lhs, rhs, atol=1e-10)
    assert torch.allclose(
        se3.compose(se3.compose(A, B), C), se3.compose(A, se3.compose(B, C)), atol=1e-12
    )
    # directions ignore translation
    d = se3.transform_directions(A, p)
    assert torch.allclose(d, se3.transform_points(A, p) - A[:3, 3], atol=1e-10)


def test_transform_points_broadcasts_and_matches_homogeneous():
    T = se3.from_Rt(
        torch.tensor(Rotation.random(6, random_state=1).as_matrix()).reshape(2, 3, 3, 3),
        torch.randn(2, 3, 3, dtype=D64),
    )
    p = torch.randn(2, 3, 5, 3, dtype=D64)
    out = se3.transform_points(T, p)
    homo = torch.cat([p, torch.ones_like(p[..., :1])], -1) @ T.transpose(-1, -2)
    assert out.shape == (2, 3, 5, 3)
    assert torch.allclose(out, homo[..., :3], atol=1e-12)
    # one transform for many point sets
    assert se3.transform_points(T[0, 0], p).shape == (2, 3, 5, 3)


def test_from_to_Rt_roundtrip_and_broadcast():
    R = torch.tensor(Rotation.random(4, random_state=2).as_matrix())
    t = torch.randn(3, dtype=D64)
    T = se3.from_Rt(R, t)
    assert T.shape == (4, 4, 4)
    R2, t2 = se3.to_Rt(T)
    assert torch.equal(R2, R) and torch.equal(t2, t.expand(4, 3))
    assert torch.equal(T[:, 3], torch.tensor([0.0, 0, 0, 1], dtype=D64).expand(4, 4))
    with pytest.raises(ValueError, match=r"R: expected shape \(\.\.\., 3, 3\)"):
        se3.from_Rt(torch.eye(4), t)


def test_is_rigid_and_check_rigid():
    T = se3.from_Rt(
        torch.tensor(Rotation.random(5, random_state=3).as_matrix()), torch.randn(5, 3, dtype=D64)
    )
    assert se3.is_rigid(T).all()
    bad = T.clone()
    bad[1, :3, :3] *= 1.1  # scaled
    bad[2, :3, 0] *= -1  # reflection
    bad[3, 3, 0] = 0.5  # projective row
    bad[4, 0, 0] = float("nan")
    assert se3.is_rigid(bad).tolist() == [True, False, False, False, False]
    assert se3.check_rigid("T", T) is T
    with pytest.raises(ValueError, match=r"T_world_device: expected rigid .* index \(1,\)"):
        se3.check_rigid("T_world_device", bad[:4])
    with pytest.raises(ValueError, match="NaN"):
        se3.check_rigid("T", bad)
    with pytest.raises(ValueError, match=r"pose: expected shape \(\.\.\., 4, 4\), got \(3, 3\)"):
        se3.check_rigid("pose", torch.eye(3))
    with pytest.raises(TypeError, match="floating"):
        se3.check_rigid("pose", torch.eye(4, dtype=torch.complex64))
    # float32 round-off of a valid pose passes the default tolerance
    assert se3.is_rigid(T.float()).all()


# --------------------------------------------------------------------------- projection
@given(rotations(4), st.integers(0, 1000))
def test_project_to_so3_is_nearest_rotation(R, seed):
    g = torch.Generator().manual_seed(seed)
    assert torch.allclose(se3.project_to_so3(R), R, atol=1e-12)
    noisy = R + 0.05 * torch.randn(R.shape, generator=g, dtype=D64)
    P = se3.project_to_so3(noisy)
    assert se3.is_rigid(se3.from_Rt(P, torch.zeros(4, 3, dtype=D64)), atol=1e-10).all()
    # scipy's from_matrix orthogonalizes with the optimal (Frobenius-nearest) method
    ref = torch.tensor(Rotation.from_matrix(noisy.numpy()).as_matrix())
    assert torch.allclose(P, ref, atol=1e-9)
    # nearest: no random rotation is closer
    others = torch.tensor(Rotation.random(64, random_state=seed).as_matrix())
    d_best = (P - noisy).square().sum((-1, -2))
    d_other = (others[None] - noisy[:, None]).square().sum((-1, -2))
    assert (d_best[:, None] <= d_other + 1e-12).all()


def test_project_to_so3_reflection_input():
    M = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=D64)) @ torch.tensor(
        Rotation.random(random_state=4).as_matrix()
    )
    P = se3.project_to_so3(M)
    assert torch.linalg.det(P) > 0.999


def test_project_to_so3_gradient_at_repeated_singular_values():
    # Near-rotations have singular values ~1 (repeated): the polar gradient must match finite
    # differences there, including exactly at a rotation.
    R = torch.tensor(Rotation.random(3, random_state=5).as_matrix())
    noisy = R + 1e-4 * torch.randn(3, 3, 3, generator=torch.Generator().manual_seed(0), dtype=D64)
    for M in (R, noisy, 2.0 * R):
        assert gradcheck(se3.project_to_so3, (M.clone().requires_grad_(),))
    gen = torch.randn(3, 3, 3, generator=torch.Generator().manual_seed(1), dtype=D64)
    assert gradcheck(se3.project_to_so3, (gen.requires_grad_(),))


# --------------------------------------------------------------------------- conversions
@given(rotvecs())
def test_axis_angle_matches_scipy_and_round_trips(v):
    vt = torch.tensor(v)
    R = se3.axis_angle_to_matrix(vt)
    ref = torch.tensor(Rotation.from_rotvec(v).as_matrix())
    assert torch.allclose(R, ref, atol=1e-12)
    back = se3.matrix_to_axis_angle(R)
    assert float(back.norm()) <= math.pi + 1e-12
    # compare rotations (at pi the axis sign is arbitrary); away from pi the vector itself
    assert torch.allclose(se3.exp_so3(back), R, atol=1e-12)
    if float(vt.norm()) < math.pi - 1e-3:
        assert torch.allclose(back, vt, atol=1e-12)
    assert torch.allclose(
        se3.log_so3(R).norm(),
        torch.tensor(min(float(np.linalg.norm(v)), math.pi), dtype=D64),
        atol=1e-9,
    )


@given(rotvecs())
def test_quaternion_matches_scipy_and_round_trips(v):
    R = torch.tensor(Rotation.from_rotvec(v).as_matrix())
    q = se3.matrix_to_quaternion(R)
    ref = torch.tensor(Rotation.from_rotvec(v).as_quat(scalar_first=True))
    ref = torch.where(ref[:1] < 0, -ref, ref)
    assert q[0] >= 0
    assert torch.allclose(q.norm(), torch.tensor(1.0, dtype=D64), atol=1e-12)
    if float(ref[0]) > 1e-6:  # away from the w = 0 sign ambiguity
        assert torch.allclose(q, ref, atol=1e-12)
    assert torch.allclose(se3.quaternion_to_matrix(q), R, atol=1e-12)
    assert torch.allclose(se3.quaternion_to_matrix(ref), R, atol=1e-12)
    assert torch.allclose(se3.quaternion_to_matrix(-3.0 * q), R, atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("angle", [0.0, 1e-7, math.pi - 1e-6, math.pi])
def test_conversions_nan_free_gradients_at_identity_and_pi(dtype, angle):
    v = torch.tensor([0.36, -0.48, 0.8], dtype=dtype) * angle
    v.requires_grad_()
    R = se3.exp_so3(v)
    (g,) = torch.autograd.grad(R.sum(), v)
    assert torch.isfinite(g).all()
    Rd = R.detach().clone().requires_grad_()
    for f in (se3.log_so3, se3.matrix_to_quaternion):
        out = f(Rd)
        (g,) = torch.autograd.grad(
            (out * torch.arange(1, out.shape[-1] + 1, dtype=dtype)).sum(), Rd
        )
        assert torch.isfinite(out).all() and torch.isfinite(g).all()
    q = se3.matrix_to_quaternion(R.detach()).requires_grad_()
    (g,) = torch.autograd.grad(se3.quaternion_to_matrix(q).sum(), q)
    assert torch.isfinite(g).all()
    ang = se3.geodesic_angle(torch.eye(3, dtype=dtype), Rd)
    (g,) = torch.autograd.grad(ang, Rd)
    assert torch.isfinite(g).all()
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert abs(float(ang.detach()) - angle) < tol


@given(rotations(2))
def test_geodesic_angle_matches_scipy(R):
    ang = se3.geodesic_angle(R[0], R[1])
    ref = (
        Rotation.from_matrix(R[0].numpy()).inv() * Rotation.from_matrix(R[1].numpy())
    ).magnitude()
    assert abs(float(ang) - ref) < 1e-9
    assert abs(float(se3.geodesic_angle(R[1], R[0])) - ref) < 1e-9
    assert float(se3.geodesic_angle(R[0], R[0])) < 1e-12


@pytest.mark.parametrize("angle", [1e-7, 1e-3, 1.0, math.pi - 1e-7])
def test_geodesic_angle_accuracy_near_0_and_pi(angle):
    R = torch.tensor(Rotation.from_rotvec([0.0, angle, 0.0]).as_matrix())
    assert (
        abs(float(se3.geodesic_angle(torch.eye(3, dtype=D64), R)) - angle) < 1e-14 + 1e-12 * angle
    )


def test_hat_is_cross_product():
    a, b = torch.randn(5, 3, dtype=D64), torch.randn(5, 3, dtype=D64)
    assert torch.allclose((se3.hat(a) @ b[..., None])[..., 0], torch.linalg.cross(a, b), atol=1e-12)


# --------------------------------------------------------------------------- averaging
@given(rotations(5, angle=general_angles), st.lists(st.floats(0.1, 3.0), min_size=5, max_size=5))
def test_quaternion_average_matches_scipy_mean(R, w):
    q = se3.matrix_to_quaternion(R)
    wt = torch.tensor(w, dtype=D64)
    mean = se3.quaternion_average(q, wt)
    ref = Rotation.from_matrix(R.numpy()).mean(weights=np.asarray(w)).as_matrix()
    assert torch.allclose(se3.quaternion_to_matrix(mean), torch.tensor(ref), atol=1e-8)
    # chordal L2 mean: the rotation average by SVD projection is the same rotation
    assert torch.allclose(se3.rotation_average(R, wt), torch.tensor(ref), atol=1e-8)


@given(
    rotations(6, angle=st.floats(0.0, 1.2)),
    rotations(1),
    st.lists(st.booleans(), min_size=6, max_size=6),
)
def test_average_invariances(R, A, flips):
    A = A[0]
    q = se3.matrix_to_quaternion(R)
    mean = se3.quaternion_to_matrix(se3.quaternion_average(q))
    # sign flips of the inputs do not matter
    sign = torch.tensor([-1.0 if f else 1.0 for f in flips], dtype=D64)[:, None]
    assert torch.allclose(
        se3.quaternion_to_matrix(se3.quaternion_average(q * sign)), mean, atol=1e-9
    )
    # left/right multiplication moves the mean the same way
    qa = se3.matrix_to_quaternion(A @ R)
    assert torch.allclose(se3.quaternion_to_matrix(se3.quaternion_average(qa)), A @ mean, atol=1e-8)
    assert torch.allclose(se3.rotation_average(A @ R), A @ se3.rotation_average(R), atol=1e-8)
    assert torch.allclose(se3.rotation_average(R @ A), se3.rotation_average(R) @ A, atol=1e-8)
    # scaling all weights does not matter; zero weight drops a sample
    w = torch.tensor([1.0, 2.0, 0.5, 1.0, 0.0, 3.0], dtype=D64)
    assert torch.allclose(se3.rotation_average(R, 7 * w), se3.rotation_average(R, w), atol=1e-10)
    keep = [0, 1, 2, 3, 5]
    assert torch.allclose(
        se3.rotation_average(R, w), se3.rotation_average(R[keep], w[keep]), atol=1e-10
    )


@given(rotations(6, angle=st.floats(0.0, 1.0)))
def test_geodesic_refinement_reaches_karcher_mean(R):
    mean = se3.rotation_average(R, geodesic_iters=8)
    residual = se3.log_so3(mean.transpose(-1, -2) @ R).mean(0)
    assert float(residual.norm()) < 1e-10  # first-order condition of the geodesic L2 mean
    chordal = se3.rotation_average(R)
    assert float(se3.log_so3(chordal.transpose(-1, -2) @ R).mean(0).norm()) >= float(
        residual.norm()
    )


def test_average_of_identical_and_two_rotations():
    R = torch.tensor(Rotation.random(random_state=7).as_matrix())
    same = R.expand(4, 3, 3)
    assert torch.allclose(se3.rotation_average(same), R, atol=1e-12)
    assert torch.allclose(
        se3.quaternion_to_matrix(se3.quaternion_average(se3.matrix_to_quaternion(same))),
        R,
        atol=1e-12,
    )
    two = torch.tensor(Rotation.random(2, random_state=8).as_matrix())
    mid = se3.interpolate_rotations(two[0], two[1], 0.5)
    assert torch.allclose(se3.rotation_average(two), mid, atol=1e-10)


# --------------------------------------------------------------------------- quaternion algebra
@given(rotvecs(), rotvecs(), rotvecs())
def test_quaternion_multiply_composes_like_matrices(a, b, c):
    qa, qb, qc = (
        se3.matrix_to_quaternion(torch.tensor(Rotation.from_rotvec(v).as_matrix()))
        for v in (a, b, c)
    )
    Ra, Rb = se3.quaternion_to_matrix(qa), se3.quaternion_to_matrix(qb)
    assert torch.allclose(
        se3.quaternion_to_matrix(se3.quaternion_multiply(qa, qb)), Ra @ Rb, atol=1e-12
    )
    lhs = se3.quaternion_multiply(se3.quaternion_multiply(qa, qb), qc)
    rhs = se3.quaternion_multiply(qa, se3.quaternion_multiply(qb, qc))
    assert torch.allclose(lhs, rhs, atol=1e-12)
    # broadcasting: one quaternion against a batch
    batch = torch.stack([qb, qc])
    assert torch.equal(se3.quaternion_multiply(qa, batch)[1], se3.quaternion_multiply(qa, qc))


@given(rotvecs(), st.integers(0, 1000))
def test_quaternion_rotate_matches_the_matrix(v, seed):
    q = se3.matrix_to_quaternion(torch.tensor(Rotation.from_rotvec(v).as_matrix()))
    p = _points(seed)
    out = se3.quaternion_rotate(q.expand(len(p), 4), p)
    assert torch.allclose(out, p @ se3.quaternion_to_matrix(q).T, atol=1e-12)
    assert torch.allclose(se3.quaternion_rotate(q, p), out, atol=0)  # q broadcasts


@given(axes, st.floats(-2 * math.pi, 2 * math.pi))
def test_quaternion_about_axis_matches_scipy(axis, angle):
    q = se3.quaternion_about_axis(torch.tensor(axis), torch.tensor(angle, dtype=D64))
    ref = Rotation.from_rotvec(axis * angle).as_matrix()
    assert torch.allclose(q.norm(), torch.tensor(1.0, dtype=D64), atol=1e-12)
    assert np.allclose(se3.quaternion_to_matrix(q).numpy(), ref, atol=1e-12)


@given(st.integers(0, 2), st.lists(st.floats(-3.1, 3.1), min_size=1, max_size=5))
def test_elementary_quaternion_and_twist_angle(axis, thetas):
    theta = torch.tensor(thetas, dtype=D64)
    e = torch.zeros(3, dtype=D64)
    e[axis] = 1.0
    q = se3.elementary_quaternion(axis, theta)
    assert torch.equal(q, se3.quaternion_about_axis(e, theta))  # equal up to the sign of zero
    off = [k for k in range(1, 4) if k != axis + 1]
    assert not torch.signbit(q[:, off]).any()  # exact +0 off the axis
    assert torch.allclose(se3.quaternion_twist_angle(q, axis), theta, atol=1e-12)


@given(st.integers(0, 2), st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(0, 2 * math.pi))
def test_twist_angle_ignores_a_perpendicular_swing(axis, theta, phi, psi):
    # a swing about an axis perpendicular to the twist axis, at angle psi in that plane
    u = torch.zeros(3, dtype=D64)
    a, b = [k for k in range(3) if k != axis]
    u[a], u[b] = math.cos(psi), math.sin(psi)
    swing = se3.quaternion_about_axis(u, torch.tensor(phi, dtype=D64))
    twist = se3.elementary_quaternion(axis, torch.tensor(theta, dtype=D64))
    q = se3.quaternion_multiply(swing, twist)
    assert math.isclose(float(se3.quaternion_twist_angle(q, axis)), theta, abs_tol=1e-9)


def test_normalize_quaternion_and_axis_validation():
    q = torch.tensor([[2.0, 0.0, 0.0, 0.0], [1.0, 1.0, -1.0, 1.0], [0.0, 0.0, 0.0, 0.0]], dtype=D64)
    n = se3.normalize_quaternion(q)
    assert torch.allclose(n[:2].norm(dim=-1), torch.ones(2, dtype=D64), atol=1e-15)
    assert torch.allclose(n[1], torch.tensor([0.5, 0.5, -0.5, 0.5], dtype=D64))
    assert torch.equal(n[2], q[2])  # zero stays zero, no NaN
    with pytest.raises(ValueError, match="axis"):
        se3.elementary_quaternion(3, torch.zeros(1))
    with pytest.raises(ValueError, match="axis"):
        se3.quaternion_twist_angle(n, -1)


# --------------------------------------------------------------------------- interpolation
@given(rotations(2, angle=general_angles), st.floats(0.0, 1.0), st.booleans())
def test_slerp_matches_scipy_and_endpoints(R, t, flip):
    q0, q1 = se3.matrix_to_quaternion(R[0]), se3.matrix_to_quaternion(R[1])
    if flip:
        q1 = -q1  # the shorter arc does not depend on the sign
    out = se3.slerp(q0, q1, t)
    ref = Slerp([0.0, 1.0], Rotation.from_matrix(R.numpy()))([t]).as_matrix()[0]
    if (
        float(se3.geodesic_angle(R[0], R[1])) < math.pi - 1e-6
    ):  # scipy and we agree off the cut locus
        assert torch.allclose(se3.quaternion_to_matrix(out), torch.tensor(ref), atol=1e-9)
    assert torch.allclose(se3.quaternion_to_matrix(se3.slerp(q0, q1, 0.0)), R[0], atol=1e-12)
    assert torch.allclose(se3.quaternion_to_matrix(se3.slerp(q0, q1, 1.0)), R[1], atol=1e-12)
    assert torch.allclose(out.norm(), torch.tensor(1.0, dtype=D64), atol=1e-12)


@given(rotations(2, angle=st.one_of(st.floats(0.0, 3.0), tiny_angles)))
def test_slerp_constant_angular_speed(R):
    q0, q1 = se3.matrix_to_quaternion(R[0]), se3.matrix_to_quaternion(R[1])
    total = float(se3.geodesic_angle(R[0], R[1]))
    ts = torch.linspace(0, 1, 9, dtype=D64)
    qs = se3.slerp(q0.expand(9, 4), q1.expand(9, 4), ts)
    Rs = se3.quaternion_to_matrix(qs)
    steps = se3.geodesic_angle(Rs[:-1], Rs[1:])
    assert torch.allclose(steps, torch.full_like(steps, total / 8), atol=1e-9)
    # the rotation-matrix form agrees with slerp
    assert torch.allclose(se3.interpolate_rotations(R[0], R[1], ts), Rs, atol=1e-9)


@given(transforms(2), st.floats(0.0, 1.0))
def test_interpolate_transforms(T, t):
    T0, T1 = T[0], T[1]
    assert torch.allclose(se3.interpolate_transforms(T0, T1, 0.0), T0, atol=1e-12)
    # at a relative half turn the geodesic is not unique: only the endpoints are defined there
    unique = float(se3.geodesic_angle(T0[:3, :3], T1[:3, :3])) < math.pi - 1e-6
    if unique:
        assert torch.allclose(se3.interpolate_transforms(T0, T1, 1.0), T1, atol=1e-9)
    Tt = se3.interpolate_transforms(T0, T1, t)
    assert se3.is_rigid(Tt, atol=1e-9)
    assert torch.allclose(Tt[:3, 3], (1 - t) * T0[:3, 3] + t * T1[:3, 3], atol=1e-12)
    # equivariance: interpolating A T0, A T1 rotates the rotation part by A
    A = se3.from_Rt(
        torch.tensor(Rotation.random(random_state=9).as_matrix()), torch.zeros(3, dtype=D64)
    )
    left = se3.interpolate_transforms(A @ T0, A @ T1, t)
    assert not unique or torch.allclose(left[:3, :3], A[:3, :3] @ Tt[:3, :3], atol=1e-9)


# --------------------------------------------------------------------------- gradients
def test_gradcheck_float64():
    g = torch.Generator().manual_seed(11)
    v = (0.7 * torch.randn(4, 3, generator=g, dtype=D64)).requires_grad_()
    p = torch.randn(4, 5, 3, generator=g, dtype=D64, requires_grad=True)
    tr = torch.randn(4, 3, generator=g, dtype=D64, requires_grad=True)

    def pose(v, tr):
        return se3.from_Rt(se3.exp_so3(v), tr)

    assert gradcheck(lambda v, tr: se3.inverse(pose(v, tr)), (v, tr))
    assert gradcheck(lambda v, tr, p: se3.transform_points(pose(v, tr), p), (v, tr, p))
    assert gradcheck(lambda v: se3.log_so3(se3.exp_so3(v)), (v,))
    R = se3.exp_so3(v.detach()).requires_grad_()
    assert gradcheck(se3.matrix_to_quaternion, (R,))
    assert gradcheck(se3.log_so3, (R,))
    q = torch.randn(4, 4, generator=g, dtype=D64, requires_grad=True)
    assert gradcheck(se3.quaternion_to_matrix, (q,))
    q0 = se3.matrix_to_quaternion(R.detach())
    t = torch.rand(4, generator=g, dtype=D64, requires_grad=True)
    assert gradcheck(
        lambda a, b, t: se3.slerp(a, b, t),
        (q0.clone().requires_grad_(), q0.flip(0).clone().requires_grad_(), t),
    )
    # near-identical quaternions: the small-angle branch
    q1 = se3.matrix_to_quaternion(se3.exp_so3(v.detach() + 1e-5)).requires_grad_()
    assert gradcheck(lambda b: se3.slerp(q0, b, 0.3), (q1,))
    assert gradcheck(
        lambda a, b: se3.geodesic_angle(se3.exp_so3(a), se3.exp_so3(b)),
        (v, v.detach().flip(0).clone().requires_grad_()),
    )
    qs = se3.matrix_to_quaternion(
        se3.exp_so3(0.5 * torch.randn(6, 3, generator=g, dtype=D64))
    ).requires_grad_()
    w = torch.rand(6, generator=g, dtype=D64).add(0.5).requires_grad_()
    assert gradcheck(se3.quaternion_average, (qs, w))
    Rs = se3.exp_so3(0.5 * torch.randn(6, 3, generator=g, dtype=D64)).requires_grad_()
    assert gradcheck(lambda R, w: se3.rotation_average(R, w), (Rs, w))
    assert gradcheck(lambda R: se3.rotation_average(R, geodesic_iters=2), (Rs,))
    T0, T1 = pose(v.detach(), tr.detach()), pose(v.detach().flip(0), tr.detach().flip(0))
    assert gradcheck(
        lambda a, b, t: se3.interpolate_transforms(a, b, t),
        (T0.requires_grad_(), T1.requires_grad_(), t),
    )


def test_float32_and_dtype_preserved():
    R = torch.tensor(Rotation.random(3, random_state=12).as_matrix(), dtype=torch.float32)
    T = se3.from_Rt(R, torch.ones(3, 3))
    for out in (
        se3.inverse(T),
        se3.project_to_so3(R),
        se3.rotation_average(R),
        se3.log_so3(R),
        se3.matrix_to_quaternion(R),
    ):
        assert out.dtype == torch.float32
    assert torch.allclose(se3.compose(T, se3.inverse(T)), torch.eye(4).expand(3, 4, 4), atol=1e-5)
