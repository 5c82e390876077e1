"""egogeom_models.models.refiner: frames, invariances, conditioning, loss, training."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom import se3
from egogeom_models.models import Refiner, RefinerConfig

J = 15
DT = torch.float64


def _rot(axis_angle):
    return se3.exp_so3(torch.as_tensor(axis_angle, dtype=DT))


def _batch(seed: int, B: int = 3, T: int = 2):
    """A consistent batch: tracked != GT poses, joints below a rig looking down and forward."""
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g, dtype=DT)  # noqa: E731
    # head pose: pitched down 20-60 deg, random yaw and roll, 1.4-1.8 m up
    yaw = r(B, T) * 2.0
    pitch = -0.35 - 0.5 * torch.rand(B, T, generator=g, dtype=DT)
    roll = 0.1 * r(B, T)
    R = (
        _rot(torch.stack([torch.zeros_like(yaw), yaw, torch.zeros_like(yaw)], -1))
        @ _rot(torch.stack([pitch, torch.zeros_like(yaw), torch.zeros_like(yaw)], -1))
        @ _rot(torch.stack([torch.zeros_like(yaw), torch.zeros_like(yaw), roll], -1))
    )
    t = torch.stack([r(B, T), 1.4 + 0.4 * torch.rand(B, T, generator=g, dtype=DT), r(B, T)], -1)
    T_wm = se3.from_Rt(R, t)
    T_wm_tr = T_wm @ se3.from_Rt(_rot(0.01 * r(B, T, 3)), 0.02 * r(B, T, 3))  # tracking error
    rig = torch.stack(
        [
            se3.from_Rt(_rot([0.6, 0.1 * s, 0.0]), torch.tensor([0.04 * s, 0.0, 0.0], dtype=DT))
            for s in (-1.0, 1.0)
        ]
    )  # (V, 4, 4) toe-out, pitched down
    rig = rig.expand(B, 2, 4, 4)
    T_wc = T_wm[:, :, None] @ rig[:, None]
    joints_world = torch.stack(
        [
            t[:, :, 0:1] + 0.3 * r(B, T, J),
            1.6 * torch.rand(B, T, J, generator=g, dtype=DT),
            t[:, :, 2:3] + 0.3 * r(B, T, J),
        ],
        -1,
    )
    joints_cam = se3.transform_points(se3.inverse(T_wc), joints_world[:, :, None])
    initial = joints_cam[:, :, 0] + 0.05 * r(B, T, J, 3)
    return {
        "joints_world": joints_world,
        "joints_cam": joints_cam,
        "T_world_cam": T_wc,
        "T_world_middle": T_wm,
        "T_world_middle_tracked": T_wm_tr,
        "T_world_cam_tracked": T_wm_tr[:, :, None] @ rig[:, None],
        "T_middle_cam": rig,
        "initial_cam": initial,
    }


def _model(frame, condition=False, seed=0):
    torch.manual_seed(seed)
    m = Refiner(
        RefinerConfig(frame=frame, condition=condition, num_joints=J, hidden=(64, 64))
    ).double()
    # the residual refiner starts as the identity; give its last layer weights so that the
    # output depends non-trivially on the input (an identity map is trivially invariant)
    torch.nn.init.normal_(m.mlp[-1].weight, std=0.1)
    torch.nn.init.normal_(m.mlp[-1].bias, std=0.1)
    return m.eval()


def _move_world(batch, G):
    """Applies the world motion G (4, 4) to every world-frame quantity; camera-frame ones stay."""
    out = dict(batch)
    for k in ("T_world_cam", "T_world_cam_tracked"):
        out[k] = G @ batch[k]
    for k in ("T_world_middle", "T_world_middle_tracked"):
        out[k] = G @ batch[k]
    out["joints_world"] = se3.transform_points(G, batch["joints_world"])
    return out


def _predict(m, batch):
    with torch.no_grad():
        return m.predict_camera(batch, m(batch))


angles = st.floats(-math.pi, math.pi)
shifts = st.floats(-5.0, 5.0)


@given(
    yaw=angles,
    tx=shifts,
    tz=shifts,
    seed=st.integers(0, 5),
    frame=st.sampled_from(["F", "L", "M"]),
    condition=st.booleans(),
)
def test_floor_preserving_world_motion_leaves_every_refiner_unchanged(
    yaw, tx, tz, seed, frame, condition
):
    """A rotation about up + a horizontal translation keeps the floor plane and gravity, hence
    F, T_F_L, T_L_F: every variant (F, F+, L+, M+, L, M) predicts the same joints in L."""
    batch = _batch(seed)
    m = _model(frame, condition)
    G = se3.from_Rt(_rot([0.0, yaw, 0.0]), torch.tensor([tx, 0.0, tz], dtype=DT))
    torch.testing.assert_close(
        _predict(m, _move_world(batch, G)), _predict(m, batch), atol=1e-9, rtol=0
    )


@given(
    aa=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    t=st.lists(shifts, min_size=3, max_size=3),
    seed=st.integers(0, 5),
    frame=st.sampled_from(["L", "M"]),
)
def test_L_and_M_refiners_ignore_any_rigid_world_motion(aa, t, seed, frame):
    batch = _batch(seed)
    m = _model(frame)
    G = se3.from_Rt(_rot(aa), torch.tensor(t, dtype=DT))
    torch.testing.assert_close(
        _predict(m, _move_world(batch, G)), _predict(m, batch), atol=1e-9, rtol=0
    )


@pytest.mark.parametrize(
    ("frame", "condition"), [("F", False), ("F", True), ("L", True), ("M", True)]
)
def test_floor_frame_variants_see_height_and_tilt(frame, condition):
    """F and the conditioned variants are NOT invariant to a vertical shift or a tilt of the world
    (the floor stays at y = 0): the invariance above is exactly the floor's symmetry group."""
    batch = _batch(1)
    m = _model(frame, condition)
    ref = _predict(m, batch)
    up = se3.from_Rt(torch.eye(3, dtype=DT), torch.tensor([0.0, 0.3, 0.0], dtype=DT))
    tilt = se3.from_Rt(_rot([0.3, 0.0, 0.0]), torch.zeros(3, dtype=DT))
    for G in (up, tilt):
        assert (_predict(m, _move_world(batch, G)) - ref).abs().max() > 1e-4


def test_refiner_reads_tracked_poses_never_ground_truth():
    batch = _batch(2)
    m = _model("F", condition=True)
    ref = _predict(m, batch)
    G = se3.from_Rt(_rot([0.2, 0.5, 0.1]), torch.tensor([0.1, 0.4, -0.3], dtype=DT))
    gt_moved = {
        **batch,
        "T_world_middle": G @ batch["T_world_middle"],
        "T_world_cam": G @ batch["T_world_cam"],
        "joints_world": batch["joints_world"] + 1.0,
    }
    torch.testing.assert_close(_predict(m, gt_moved), ref)
    tr_moved = {**batch, "T_world_middle_tracked": G @ batch["T_world_middle_tracked"]}
    assert (_predict(m, tr_moved) - ref).abs().max() > 1e-4
    assert m.inputs == {"initial_cam", "T_world_middle_tracked", "T_middle_cam"}


@pytest.mark.parametrize("frame", ["L", "M", "F"])
def test_untrained_refiner_is_identity_and_loss_is_in_frame(frame):
    batch = _batch(4)
    m = Refiner(RefinerConfig(frame=frame, num_joints=J, hidden=(32,))).double()
    out = m(batch)
    assert out["joints_frame"].shape == (3, J, 3) and out["T_frame_L"].shape == (3, 4, 4)
    torch.testing.assert_close(m.predict_camera(batch, out), batch["initial_cam"][:, -1])
    loss, parts = m.loss(batch, out)
    # targets mapped with the same rigid transform: the squared error equals the one in L
    ref = (batch["initial_cam"][:, -1] - batch["joints_cam"][:, -1, 0]).square().mean()
    torch.testing.assert_close(loss, ref)
    assert parts["mpjpe_mm"] > 0


def test_refiner_gradcheck_and_config_errors():
    batch = _batch(5, B=2, T=1)
    m = _model("F", condition=True)
    x0 = batch["initial_cam"].clone().requires_grad_(True)

    def f(x):
        b = {**batch, "initial_cam": x}
        return m.predict_camera(b, m(b))

    assert torch.autograd.gradcheck(f, (x0,), eps=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="frame"):
        Refiner(RefinerConfig(frame="X"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="initial_cam"):
        m({**batch, "initial_cam": batch["initial_cam"][:, :, :5]})


def test_refiner_loss_decreases_in_every_frame():
    torch.manual_seed(0)
    batch = {k: v.float() for k, v in _batch(6, B=32, T=1).items()}
    # a learnable first-stage error: a constant bias in the camera
    batch["initial_cam"] = batch["joints_cam"][:, :, 0] + torch.tensor([0.05, -0.08, 0.1])
    for frame, cond in (("L", False), ("F", False), ("F", True)):
        m = Refiner(RefinerConfig(frame=frame, condition=cond, num_joints=J, hidden=(128, 128)))
        opt = torch.optim.AdamW(m.parameters(), 1e-3)
        losses = []
        for _ in range(40):
            loss, _ = m.loss(batch, m(batch))
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        assert all(math.isfinite(v) for v in losses)
        assert losses[-1] < 0.5 * losses[0], (frame, cond, losses[0], losses[-1])
