"""Deterministic weights and inputs shared by the framevision fixtures and their tests.

``tests/fixtures/framevision/README.md`` says how the fixtures were made: the FRAME reference
implementation's own modules were built, given :func:`seeded_state_dict` weights, run on
:func:`backbone_inputs` / :func:`stf_inputs`, and their outputs stored. The tests rebuild the
same weights and inputs from the same seeds (a digest of the inputs is stored to prove it).
"""

from __future__ import annotations

import hashlib
import math
import zlib

import torch
from torch import Tensor

from egogeom import se3
from egogeom.synth.rig import fisheye_camera


def _generator(key: str, seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed * 1_000_003 + zlib.crc32(key.encode()))


def seeded_tensor(key: str, shape: tuple[int, ...], seed: int) -> Tensor:
    """A non-trivial float32 value for the weight ``key`` (a reference state-dict name): He-scaled
    convolutions and linears, BatchNorm statistics away from (0, 1), temperatures in [5, 15]."""
    g = _generator(key, seed)
    name = key.rsplit(".", 1)[-1]
    if name == "num_batches_tracked":
        return torch.tensor(7, dtype=torch.long)
    if name == "running_var":
        return torch.rand(shape, generator=g) * 1.5 + 0.5
    if name == "running_mean":
        return torch.randn(shape, generator=g) * 0.2
    if name == "beta" and "softargmax" in key:
        return torch.rand(shape, generator=g) * 10 + 5
    if len(shape) == 1:  # biases, norm scales and shifts
        base = 1.0 if name == "weight" else 0.0
        return base + torch.randn(shape, generator=g) * 0.1
    fan_in = math.prod(shape[1:])
    gain = 2.0 if len(shape) == 4 else 1.0
    # The random trunk's features grow to ~1e2: a small last head layer keeps the heatmaps at a
    # few units, so the soft-argmax is neither flat nor a hard argmax.
    if key.endswith("keypoint_predictor.head.3.weight"):
        gain *= 1e-5
    return torch.randn(shape, generator=g) * math.sqrt(gain / fan_in)


def seeded_state_dict(shapes: dict[str, list[int]], seed: int) -> dict[str, Tensor]:
    """``{key: seeded_tensor(key, shape, seed)}`` in the reference's key layout."""
    return {k: seeded_tensor(k, tuple(s), seed) for k, s in shapes.items()}


def frame_lens_normalized(size: int, views: int = 2) -> tuple[Tensor, Tensor]:
    """``K (V, 3, 3)`` of a 1 x 1 image and ``d (V, 4)``: the project's 190-degree
    FRAME-like Kannala-Brandt lens at ``size`` px, the views' centres and focals a little
    apart."""
    cam = fisheye_camera(size, dtype=torch.float64)
    K, d = cam.to_K_d()
    Ks, ds = [], []
    for v in range(views):
        Kv = K.clone()
        Kv[0, 0] *= 1 + 0.01 * v
        Kv[1, 1] *= 1 - 0.01 * v
        Kv[0, 2] += 1.5 * v
        Kv[1, 2] -= 1.0 * v
        Kv[0] /= size
        Kv[1] /= size
        Ks.append(Kv)
        ds.append(d * (1 + 0.1 * v))
    return torch.stack(Ks).float(), torch.stack(ds).float()


def backbone_inputs(size: int, batch: int, steps: int, seed: int) -> dict[str, Tensor]:
    """``images (B, T, 2, 3, size, size)`` ImageNet-normalised-like, ``K (B, 2, 3, 3)``,
    ``d (B, 2, 4)``."""
    g = torch.Generator().manual_seed(seed)
    images = torch.randn(batch, steps, 2, 3, size, size, generator=g)
    K, d = frame_lens_normalized(size)
    return {"images": images, "K": K.expand(batch, 2, 3, 3).clone(), "d": d.expand(batch, 2, 4)}


def stf_inputs(batch: int, steps: int, joints: int, seed: int) -> dict[str, Tensor]:
    """Per-view joints in each camera ``(B, T, 2, J, 3)`` in front of the cameras, the rig
    ``left2middle``/``right2middle (B, 4, 4)`` and a walking, turning, nodding
    ``middle2world (B, T, 4, 4)`` about 1.6 m above a y-up floor."""
    g = torch.Generator().manual_seed(seed)
    joints_cc = torch.randn(batch, steps, 2, joints, 3, generator=g, dtype=torch.float64) * 0.25
    joints_cc = joints_cc + torch.tensor([0.0, 0.5, 0.45], dtype=torch.float64)
    x = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    l2m = se3.from_Rt(se3.exp_so3(x * -0.7), torch.tensor([-0.05, 0.0, 0.0], dtype=torch.float64))
    r2m = se3.from_Rt(se3.exp_so3(x * -0.7), torch.tensor([0.05, 0.0, 0.0], dtype=torch.float64))
    t = torch.arange(steps, dtype=torch.float64)
    phase = torch.rand(batch, 1, generator=g, dtype=torch.float64) * 6.28
    yaw = phase + 0.05 * t
    pitch = 0.2 * torch.sin(0.3 * t + phase)
    rot = torch.stack([pitch, yaw, 0.05 * torch.cos(0.2 * t) + 0 * phase], -1)
    R = se3.exp_so3(rot)
    pos = torch.stack(
        [0.03 * t + 0 * phase, 1.6 + 0.02 * torch.sin(t) + 0 * phase, 0.01 * t + phase], -1
    )
    m2w = se3.from_Rt(R, pos)
    return {
        "joints_3D_cc": joints_cc.float(),
        "left2middle": l2m.expand(batch, 4, 4).float().clone(),
        "right2middle": r2m.expand(batch, 4, 4).float().clone(),
        "middle2world": m2w.float(),
    }


def digest(tensors: dict[str, Tensor]) -> str:
    """SHA-256 over the named tensors' bytes (sorted by name)."""
    h = hashlib.sha256()
    for k in sorted(tensors):
        h.update(k.encode())
        h.update(tensors[k].detach().contiguous().cpu().numpy().tobytes())
    return h.hexdigest()
