"""Natural head motion through the neck joint, within its limits."""

import math

import numpy as np
import pytest
import torch

from egogeom.synth.clips import load_clip
from egogeom.synth.head_motion import HEAD_LIMITS_DEG, _euler_yzx, add_head_motion
from egogeom.synth.humanoid import JOINT_NAMES
from egogeom.synth.motion_augment import repeat

NECK = JOINT_NAMES.index("neck")


def test_head_motion_statistics_and_limits():
    c = repeat(load_clip("walk", dtype=torch.float64), 120.0)
    h, added = add_head_motion(c, np.random.default_rng(2))
    assert added.shape == (c.n_frames, 3)
    assert float(added[:, 0].mean()) == pytest.approx(math.radians(-19), abs=math.radians(6))
    assert float(added[:, 1].std()) == pytest.approx(math.radians(25), rel=0.35)
    e = torch.rad2deg(_euler_yzx(h.joint_rot[:, NECK]))  # yaw, pitch, roll
    for k, col in (("yaw", 0), ("pitch", 1), ("roll", 2)):
        lo, hi = HEAD_LIMITS_DEG[k]
        assert lo - 1e-6 <= float(e[:, col].min()) and float(e[:, col].max()) <= hi + 1e-6
    # smooth: at most a few degrees per frame at 30 fps
    d = 2 * torch.acos((h.joint_rot[1:, NECK] * h.joint_rot[:-1, NECK]).sum(-1).abs().clamp(max=1))
    assert float(torch.rad2deg(d).max()) < 6.0
    # only the neck changed
    others = [i for i in range(12) if i != NECK]
    assert torch.equal(h.joint_rot[:, others], c.joint_rot[:, others])
