"""DeepMimic clips: loading, resampling, the clips' slerp."""

import json

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from egogeom.synth.clips import CLIP_NAMES, clip_path, load_clip, quat_slerp, resample


def test_all_15_clips_load():
    assert len(CLIP_NAMES) == 15 and len(set(CLIP_NAMES)) == 15
    total = 0.0
    for name in CLIP_NAMES:
        c = load_clip(name)
        frames = json.loads(clip_path(name).read_text())["Frames"]
        assert c.fps == 30.0 and c.root_pos.dtype == torch.float32
        assert c.duration == pytest.approx(sum(f[0] for f in frames[:-1]), abs=1 / 30)
        assert torch.allclose(c.joint_rot.norm(dim=-1), torch.ones(()), atol=1e-5)
        # no sign flips between neighbouring frames
        assert ((c.joint_rot[1:] * c.joint_rot[:-1]).sum(-1) > 0).all()
        total += c.duration
    assert 30 < total < 40  # "~35 s" of real motion
    with pytest.raises(ValueError, match="clip name"):
        load_clip("moonwalk")


def test_resample_at_native_rate_reproduces_file():
    frames = np.array(json.loads(clip_path("walk").read_text())["Frames"])
    c = load_clip("walk", fps=1 / frames[0, 0], dtype=torch.float64)
    assert c.n_frames == len(frames)
    np.testing.assert_allclose(c.root_pos.numpy(), frames[:, 1:4], atol=1e-9)
    q = frames[:, 4:8] / np.linalg.norm(frames[:, 4:8], axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs((c.root_rot.numpy() * q).sum(-1)), 1.0, atol=1e-9)
    knee = frames[:, 8 + 12]  # duration, root pos, root quat, chest, neck, right hip, right knee
    np.testing.assert_allclose(
        2 * torch.atan2(c.joint_rot[:, 3, 3], c.joint_rot[:, 3, 0]).numpy(), knee, atol=1e-9
    )
    up = resample(c, 2 * c.fps)
    assert torch.allclose(up.root_pos[::2], c.root_pos[: up.root_pos[::2].shape[0]], atol=1e-9)


@given(st.lists(st.floats(-1, 1), min_size=8, max_size=8), st.floats(0, 1))
def test_slerp_properties(v, t):
    a = torch.tensor(v[:4], dtype=torch.float64)
    b = torch.tensor(v[4:], dtype=torch.float64)
    if a.norm() < 0.1 or b.norm() < 0.1:
        return
    a, b = a / a.norm(), b / b.norm()
    q = quat_slerp(a, b, torch.tensor(t, dtype=torch.float64))
    assert abs(float(q.norm()) - 1) < 1e-12
    assert torch.allclose(
        quat_slerp(a, b, torch.tensor(0.0, dtype=torch.float64)).abs(), a.abs(), atol=1e-9
    ) or torch.allclose(quat_slerp(a, b, torch.tensor(0.0, dtype=torch.float64)), a, atol=1e-9)
    # constant angular speed: angle(a, q) = t * angle(a, b)
    ang = lambda x, y: 2 * torch.acos((x * y).sum().abs().clamp(max=1.0))  # noqa: E731
    assert float(ang(a, q)) == pytest.approx(t * float(ang(a, b)), abs=1e-6)
