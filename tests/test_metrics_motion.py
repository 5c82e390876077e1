"""Jitter, jerk, foot sliding, NPP, MPE: closed forms, invariances, layouts, errors."""

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom import metrics as M
from egogeom.skeleton import MO2CAP2

seeds = st.integers(0, 2**31 - 1)
FEET = MO2CAP2.feet


def motion(seed, shape=(20, 15), dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, 3, generator=g, dtype=dtype) * 0.3 + torch.tensor(
        [0.0, 1.0, 0.0], dtype=dtype
    )


@given(seeds, st.integers(3, 30))
def test_jitter_zero_on_constant_velocity(seed, t):
    g = torch.Generator().manual_seed(seed)
    p0 = torch.randn(15, 3, generator=g, dtype=torch.float64)
    v = torch.randn(15, 3, generator=g, dtype=torch.float64)
    x = p0 + torch.arange(t, dtype=torch.float64)[:, None, None] * v
    assert M.jitter(x) < 1e-9
    if t >= 4:
        assert M.jerk(x, fps=30) < 1e-6


def test_jitter_and_jerk_closed_form():
    # x(t) = a t^2 / 2 (per frame): second difference = a exactly
    a = torch.tensor([0.003, -0.004, 0.0], dtype=torch.float64)  # 5 mm per frame^2
    t = torch.arange(10, dtype=torch.float64)[:, None, None]
    x = 0.5 * a * t**2 + torch.zeros(1, 15, 3, dtype=torch.float64)
    assert torch.allclose(M.jitter(x), torch.tensor(5.0, dtype=torch.float64))
    assert M.jitter(x, reduction="none").shape == (8, 15)
    # cubic x = c t^3 / 6 in seconds: jerk = c exactly
    fps = 30.0
    c = 2.0
    ts = torch.arange(12, dtype=torch.float64) / fps
    y = torch.zeros(12, 15, 3, dtype=torch.float64)
    y[..., 0] = (c * ts**3 / 6)[:, None]
    assert torch.allclose(M.jerk(y, fps), torch.tensor(c, dtype=torch.float64))
    assert M.jerk(y, fps, reduction="none").shape == (9, 15)


def test_foot_sliding_known_speed():
    # every foot at 1 cm height slides at 0.2 m/s along x (and bobs vertically, which is ignored)
    fps, t = 30.0, 10
    x = torch.zeros(t, 15, 3, dtype=torch.float64)
    x[..., 1] = 1.0  # body high above the floor
    steps = torch.arange(t, dtype=torch.float64)
    for j in FEET:
        x[:, j, 0] = 0.2 * steps / fps
        x[:, j, 1] = 0.01 + 0.005 * (steps % 2)
    assert torch.allclose(M.foot_sliding(x, fps), torch.tensor(20.0, dtype=torch.float64))
    # z-up version of the same motion
    xz = x[..., [0, 2, 1]]
    assert torch.allclose(M.foot_sliding(xz, fps, up="z"), torch.tensor(20.0, dtype=torch.float64))
    # a raised floor puts the feet below it: still contact (height < 5 cm)
    assert torch.allclose(
        M.foot_sliding(x, fps, floor_height=0.03), torch.tensor(20.0, dtype=torch.float64)
    )
    # feet above the threshold: no contact, FS = 0
    assert M.foot_sliding(x + torch.tensor([0.0, 0.1, 0.0], dtype=torch.float64), fps) == 0
    # contact needs both frames: lift the feet every third frame
    y = x.clone()
    y[::3, list(FEET), 1] = 0.5
    none = M.foot_sliding(y, fps, reduction="none")
    contact = M.foot_contact(y)
    assert none.shape == contact.shape == (t - 1, 4)
    assert torch.equal(contact[:, 0], torch.tensor([False, True, False] * 3))
    assert torch.allclose(M.foot_sliding(y, fps), torch.tensor(20.0, dtype=torch.float64))


@given(seeds)
def test_foot_sliding_zero_for_static_feet(seed):
    x = motion(seed)
    x[:, list(FEET), :] = x[0, list(FEET), :] * torch.tensor([1.0, 0.0, 1.0]) + torch.tensor(
        [0.0, 0.02, 0.0]
    )
    assert M.foot_sliding(x, 30.0) == 0
    # vertical foot motion only: still zero
    x[:, list(FEET), 1] = torch.linspace(0.0, 0.04, x.shape[0], dtype=x.dtype)[:, None]
    assert M.foot_sliding(x, 30.0) == 0


def test_npp_mpe_closed_form():
    x = torch.zeros(4, 15, 3, dtype=torch.float64)
    x[..., 1] = 0.5
    assert M.npp(x) == 100 and M.mpe(x) == 0
    x[1, 3, 1] = -0.02  # 20 mm deep
    x[2, 5, 1] = -0.04  # 40 mm deep
    x[2, 6, 1] = -0.00  # on the floor: not penetrating
    assert torch.allclose(M.npp(x), torch.tensor(50.0, dtype=torch.float64))
    assert torch.allclose(M.mpe(x), torch.tensor(30.0, dtype=torch.float64))
    assert torch.equal(
        M.npp(x, reduction="none"), torch.tensor([100.0, 0.0, 0.0, 100.0], dtype=torch.float64)
    )
    assert M.mpe(x, reduction="none")[2, 5] == pytest.approx(40.0)
    # floor at y = 0.6: every joint 10 cm below (except the deeper ones)
    assert M.npp(x, floor_height=0.6) == 0
    # a tilted "up" vector works: up along (0, 1, 1)/sqrt2, point at y=z=-0.1 is 0.1*sqrt2 deep
    p = torch.zeros(1, 1, 3, dtype=torch.float64)
    p[..., 1:] = -0.1
    assert torch.allclose(
        M.mpe(p, up=torch.tensor([0.0, 1.0, 1.0])),
        torch.tensor(100 * math.sqrt(2), dtype=torch.float64),
    )


@given(seeds, st.floats(0.0, 3.0))
def test_above_floor_gives_npp_100_mpe_0(seed, lift):
    x = motion(seed, (6, 15))
    x[..., 1] = x[..., 1].abs() + lift
    assert M.npp(x) == 100 and M.mpe(x) == 0


@given(seeds, st.sampled_from(["jitter", "jerk", "foot_sliding", "npp", "mpe"]))
def test_batch_layout_independent(seed, name):
    x = motion(seed, (2, 3, 12, 15))
    x[..., 1] -= 0.9  # some joints near/under the floor
    f = getattr(M, name)
    kw = {"fps": 30.0} if name in ("jerk", "foot_sliding") else {}
    assert torch.allclose(f(x, **kw), f(x.reshape(6, 12, 15, 3), **kw))
    assert torch.allclose(
        f(x, reduction="none", **kw).flatten(0, 1),
        f(x.reshape(6, 12, 15, 3), reduction="none", **kw),
    )


def test_bad_input_errors():
    x = motion(0, (2, 15))
    with pytest.raises(ValueError, match="at least 3 frames"):
        M.jitter(x)
    with pytest.raises(ValueError, match="at least 4 frames"):
        M.jerk(motion(0, (3, 15)), 30)
    with pytest.raises(ValueError, match="time axis"):
        M.jitter(torch.zeros(15, 3))
    with pytest.raises(ValueError, match="fps"):
        M.foot_sliding(motion(0, (5, 15)), 0.0)
    with pytest.raises(ValueError, match="feet="):
        M.foot_sliding(motion(0, (5, 14)), 30.0)
    with pytest.raises(ValueError, match="up"):
        M.npp(x, up="w")
    y = motion(0, (5, 15))
    y[2, 2, 2] = float("inf")
    with pytest.raises(ValueError, match="joints: contains NaN"):
        M.jitter(y)
    # explicit feet override the default set
    assert M.foot_sliding(motion(1, (5, 14)), 30.0, feet=[0, 1]) >= 0
