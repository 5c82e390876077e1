"""VR headset tracking ("on_device_poses") from ground-truth device poses, with SLAM-like noise.

Model (all deterministic from a seed):

* **drift** -- a random walk starting at zero on the first frame (the tracker's map is aligned to
  the world there), sampled at knots about ``knot_s`` apart and interpolated linearly between them
  (a smooth, slow error): translation (3 axes), yaw about ``up`` and tilt about two horizontal
  axes. The step size is set so that the drift's standard deviation *at the last frame* equals the
  given value (``translation_drift`` is the RMS length of the 3D error; ``yaw_drift`` and
  ``tilt_drift`` are per-angle), whatever the sequence length. Gravity is observable by the IMU,
  so tilt drift is much smaller than yaw drift.
* **jitter** -- white noise per frame in the device frame (mm, sub-degree).
* **relocalisation jumps** (off by default) -- at Poisson times (``jump_rate`` per second) the
  drift takes a step of ``jump_translation`` (RMS, m) and ``jump_yaw`` (std, rad).

The drift rotates each pose about its own position (``R' = R_drift R``, ``p' = p + t_drift``),
so it does not turn into a lever-arm translation far from the world origin; jitter then acts
in the device frame: ``T' = [R_drift R, p + t_drift] @ exp(jitter)``. Outputs are rigid.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
from torch import Tensor

from egogeom import se3
from egogeom._checks import as_tensor, check_trailing
from egogeom.frames import resolve_up

__all__ = ["TrackingNoise", "track_poses", "drift_walk"]


@dataclasses.dataclass(frozen=True)
class TrackingNoise:
    """Parameters of the SLAM noise model (metres, radians, seconds; see the module docstring)."""

    translation_drift: float = 0.01
    yaw_drift: float = math.radians(0.5)
    tilt_drift: float = math.radians(0.05)
    translation_jitter: float = 0.001
    rotation_jitter: float = math.radians(0.1)
    knot_s: float = 2.0
    jump_rate: float = 0.0
    jump_translation: float = 0.02
    jump_yaw: float = math.radians(1.0)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"TrackingNoise.{f.name}: expected a finite value >= 0, got {v!r}")
        if self.knot_s <= 0:
            raise ValueError(f"TrackingNoise.knot_s: expected > 0, got {self.knot_s!r}")


def drift_walk(
    n_frames: int, fps: float, std_end: np.ndarray, knot_s: float, rng: np.random.Generator
) -> np.ndarray:
    """``(n_frames, D)`` piecewise-linear random walk: 0 at frame 0, std ``std_end (D,)`` last.

    Knots are evenly spaced over the sequence, about ``knot_s`` apart; the last frame is a knot,
    so its value is a sum of ``n_knots`` independent steps of std ``std_end / sqrt(n_knots)``.
    """
    std_end = np.asarray(std_end, dtype=np.float64)
    if n_frames <= 1:
        return np.zeros((n_frames, std_end.shape[0]))
    duration = (n_frames - 1) / fps
    n_knots = max(1, math.ceil(duration / knot_s - 1e-9))
    steps = rng.standard_normal((n_knots, std_end.shape[0])) * (std_end / math.sqrt(n_knots))
    knots = np.concatenate([np.zeros((1, std_end.shape[0])), np.cumsum(steps, 0)])
    t_knots = np.linspace(0.0, duration, n_knots + 1)
    t = np.arange(n_frames) / fps
    return np.stack([np.interp(t, t_knots, knots[:, d]) for d in range(std_end.shape[0])], -1)


def _horizontal_axes(up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    a = np.cross(up, helper)
    a /= np.linalg.norm(a)
    return a, np.cross(up, a)


def track_poses(
    T_world_device: Tensor,
    fps: float,
    seed: int | np.random.Generator,
    noise: TrackingNoise = TrackingNoise(),
    up: str | Tensor = "y",
) -> Tensor:
    """Simulated on-device tracking of a sequence of device poses.

    Args:
        T_world_device: ``(T, 4, 4)`` ground-truth device poses (rigid).
        fps: frame rate (Hz) -- the drift's knots and jump rate are in seconds.
        seed: int seed or a numpy Generator (the result is a deterministic function of it).
        noise: the noise model.
        up: world up (``"y"`` default, ``"z"`` or a 3-vector): the yaw axis.

    Returns:
        ``(T, 4, 4)`` tracked poses, rigid, dtype/device of the input.
    """
    T_world_device = as_tensor("T_world_device", T_world_device)
    check_trailing("T_world_device", T_world_device, (None, 4, 4))
    if T_world_device.ndim != 3:
        raise ValueError(
            f"T_world_device: expected shape (T, 4, 4), got {tuple(T_world_device.shape)}"
        )
    if not (isinstance(fps, (int, float)) and fps > 0):
        raise ValueError(f"fps: expected a positive number, got {fps!r}")
    se3.check_rigid("T_world_device", T_world_device)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    n = T_world_device.shape[0]
    u = resolve_up(up, torch.float64).cpu().numpy()
    u = u / np.linalg.norm(u)
    h1, h2 = _horizontal_axes(u)

    s = noise.translation_drift / math.sqrt(3.0)
    drift = drift_walk(
        n,
        fps,
        np.array([s, s, s, noise.yaw_drift, noise.tilt_drift, noise.tilt_drift]),
        noise.knot_s,
        rng,
    )
    if noise.jump_rate > 0 and n > 1:
        t = np.arange(n) / fps
        n_jumps = rng.poisson(noise.jump_rate * t[-1])
        times = np.sort(rng.uniform(0.0, t[-1], n_jumps))
        js = noise.jump_translation / math.sqrt(3.0)
        steps = rng.standard_normal((n_jumps, 6)) * np.array([js, js, js, noise.jump_yaw, 0.0, 0.0])
        for when, step in zip(times, steps, strict=True):
            drift[t >= when] += step
    jitter = rng.standard_normal((n, 6)) * np.array(
        [noise.rotation_jitter] * 3 + [noise.translation_jitter] * 3
    )

    T = T_world_device.detach().to(torch.float64).cpu()
    rot_drift = torch.from_numpy(drift[:, 3:4] * u + drift[:, 4:5] * h1 + drift[:, 5:6] * h2)
    R = se3.exp_so3(rot_drift) @ T[:, :3, :3]
    p = T[:, :3, 3] + torch.from_numpy(drift[:, :3])
    jit = se3.from_Rt(se3.exp_so3(torch.from_numpy(jitter[:, :3])), torch.from_numpy(jitter[:, 3:]))
    out = se3.from_Rt(R, p) @ jit
    return out.to(dtype=T_world_device.dtype, device=T_world_device.device)
