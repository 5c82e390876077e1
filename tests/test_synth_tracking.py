"""SLAM-like tracked device poses: drift statistics, rigidity, determinism."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom import se3
from egogeom.synth.tracking import TrackingNoise, drift_walk, track_poses

FPS = 30.0


def _walk(n=600, dtype=torch.float64):
    """A device moving around the room with a turning heading (y up)."""
    t = torch.arange(n, dtype=torch.float64) / FPS
    yaw = 0.5 * t
    R = se3.exp_so3(torch.stack([0.1 * torch.sin(t), yaw, 0.05 * torch.cos(2 * t)], -1))
    p = torch.stack([torch.cos(0.3 * t), 1.5 + 0.02 * torch.sin(3 * t), torch.sin(0.3 * t)], -1)
    return se3.from_Rt(R, p).to(dtype)


Y_UP = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)


def _errors(T_gt, T_tr, up=Y_UP):
    """Position error (T, 3), yaw error (T,), tilt error (T,) of tracked vs ground truth."""
    dp = T_tr[..., :3, 3] - T_gt[..., :3, 3]
    dR = T_tr[..., :3, :3] @ T_gt[..., :3, :3].transpose(-1, -2)  # world-side rotation error
    w = se3.log_so3(dR)
    yaw = w @ up
    tilt = (w - yaw[..., None] * up).norm(dim=-1)
    return dp, yaw, tilt


def test_drift_statistics_in_range():
    """The drift's spread at the last frame: ~1 cm, ~0.5 deg yaw, much less tilt (400 seeds of
    a 2 s sequence with 0.5 s knots: the end spread is set per sequence, whatever its length)."""
    T = _walk(61)
    drift_only = TrackingNoise(translation_jitter=0.0, rotation_jitter=0.0, knot_s=0.5)
    ends_p, ends_yaw, ends_tilt = [], [], []
    for seed in range(400):
        dp, yaw, tilt = _errors(T, track_poses(T, FPS, seed, drift_only))
        ends_p.append(dp[-1].norm().item())
        ends_yaw.append(yaw[-1].item())
        ends_tilt.append(tilt[-1].item())
    rms_p = math.sqrt(np.mean(np.square(ends_p)))
    rms_yaw = math.degrees(math.sqrt(np.mean(np.square(ends_yaw))))
    rms_tilt = math.degrees(math.sqrt(np.mean(np.square(ends_tilt))))
    assert 0.009 < rms_p < 0.011  # ~1 cm over the sequence (sampling sd ~2.5 %)
    assert 0.45 < rms_yaw < 0.55  # ~0.5 deg (sampling sd ~3.5 %)
    assert rms_tilt < 0.1 and rms_tilt < 0.2 * rms_yaw  # gravity is observable: much less tilt


def test_drift_of_a_long_sequence():
    T = _walk(900)  # 30 s, 15 knots
    dp, yaw, _ = _errors(
        T, track_poses(T, FPS, 1, TrackingNoise(translation_jitter=0.0, rotation_jitter=0.0))
    )
    assert 0.001 < dp[-1].norm().item() < 0.04 and abs(math.degrees(yaw[-1].item())) < 2.0
    assert dp.norm(dim=-1).max().item() < 0.05


def test_jitter_is_white_and_mm_level():
    T = _walk(600)
    jitter_only = TrackingNoise(translation_drift=0.0, yaw_drift=0.0, tilt_drift=0.0)
    dp, yaw, tilt = _errors(T, track_poses(T, FPS, 0, jitter_only))
    assert dp.std(0).mean().item() == pytest.approx(0.001, rel=0.15)  # 1 mm per axis
    assert math.degrees(yaw.std().item()) == pytest.approx(0.1, rel=0.15)  # 0.1 deg per axis
    # white: consecutive errors are uncorrelated
    x = dp[:, 0] - dp[:, 0].mean()
    assert abs(float((x[1:] * x[:-1]).mean() / (x * x).mean())) < 0.15
    assert (
        track_poses(T, FPS, 0, TrackingNoise(0.0, 0.0, 0.0, 0.0, 0.0)).sub(T).abs().max().item()
        < 1e-12
    )


def test_first_frame_error_is_jitter_only_and_error_is_slow():
    T = _walk(300)
    out = track_poses(T, FPS, 7, TrackingNoise(translation_jitter=0.0, rotation_jitter=0.0))
    dp, yaw, tilt = _errors(T, out)
    assert dp[0].norm().item() < 1e-12 and abs(yaw[0].item()) < 1e-12
    # drift only: piecewise linear, so per-frame changes are tiny compared with the total
    assert (dp[1:] - dp[:-1]).norm(dim=-1).max().item() < 5e-4


def test_rigid_outputs_dtypes_and_determinism():
    T = _walk(120)
    a = track_poses(T, FPS, 3)
    b = track_poses(T, FPS, np.random.default_rng(3))
    c = track_poses(T, FPS, 4)
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert bool(se3.is_rigid(a, 1e-9).all())
    f = track_poses(T.float(), FPS, 3)
    assert f.dtype == torch.float32 and bool(se3.is_rigid(f, 1e-5).all())
    assert torch.allclose(f.double(), a, atol=1e-5)


def test_z_up_yaw_drift_is_about_z():
    T = _walk(300)
    flip = se3.from_Rt(
        se3.exp_so3(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=torch.float64)),
        torch.zeros(3, dtype=torch.float64),
    )
    Tz = flip @ T  # y-up world -> z-up world
    noise = TrackingNoise(translation_jitter=0.0, rotation_jitter=0.0, tilt_drift=0.0)
    out = track_poses(Tz, FPS, 11, noise, up="z")
    _, yaw, tilt = _errors(Tz, out, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
    assert tilt.abs().max().item() < 1e-9 and yaw.abs().max().item() > 1e-4


def test_relocalisation_jumps_off_by_default_on_when_asked():
    T = _walk(900)
    quiet = TrackingNoise(translation_jitter=0.0, rotation_jitter=0.0)
    jumpy = TrackingNoise(
        translation_jitter=0.0, rotation_jitter=0.0, jump_rate=0.5, jump_translation=0.05
    )
    steps_off, steps_on = [], []
    for seed in range(10):
        dp, _, _ = _errors(T, track_poses(T, FPS, seed, quiet))
        steps_off.append((dp[1:] - dp[:-1]).norm(dim=-1).max().item())
        dp, _, _ = _errors(T, track_poses(T, FPS, seed, jumpy))
        steps_on.append((dp[1:] - dp[:-1]).norm(dim=-1).max().item())
    assert max(steps_off) < 2e-3
    assert max(steps_on) > 0.02


@given(st.integers(2, 2000), st.floats(5.0, 120.0), st.floats(0.2, 10.0))
def test_drift_walk_starts_at_zero_with_the_end_std(n, fps, knot_s):
    rng = np.random.default_rng(0)
    w = drift_walk(n, fps, np.array([1.0, 2.0]), knot_s, rng)
    assert w.shape == (n, 2) and np.all(w[0] == 0) and np.isfinite(w).all()
    # the end value is a sum of independent steps whose variances add up to std_end^2
    duration = (n - 1) / fps
    n_knots = max(1, math.ceil(duration / knot_s - 1e-9))
    rng = np.random.default_rng(0)
    steps = rng.standard_normal((n_knots, 2)) * (np.array([1.0, 2.0]) / math.sqrt(n_knots))
    assert np.allclose(w[-1], steps.sum(0))


def test_validation():
    T = _walk(10)
    with pytest.raises(ValueError, match="T_world_device"):
        track_poses(T[0], FPS, 0)
    with pytest.raises(ValueError, match="fps"):
        track_poses(T, 0.0, 0)
    bad = T.clone()
    bad[3, 0, 0] = 2.0
    with pytest.raises(ValueError, match="rigid"):
        track_poses(bad, FPS, 0)
    with pytest.raises(ValueError, match="yaw_drift"):
        TrackingNoise(yaw_drift=-1.0)
    with pytest.raises(ValueError, match="knot_s"):
        TrackingNoise(knot_s=0.0)
