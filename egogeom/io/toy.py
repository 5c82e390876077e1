"""A small, self-consistent FRAME-layout dataset from random numbers (tests and benchmarks).

Not a motion model (that is ``egogeom.synth``): joints are random points below a head-mounted
rig looking down, but every stored quantity agrees with every other exactly as on real data —
``joints3D_cc = inv(T_world_cam) @ joints_3D`` and ``joints2D`` is the Kannala-Brandt projection
of ``joints3D_cc`` — so ``egogeom check`` passes at 1e-3 px.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egogeom.io import layout
from egogeom.io.writer import write_action, write_sequence_meta
from egogeom.skeleton import FRAME69

__all__ = ["toy_rig", "toy_action", "write_toy_dataset"]

# Camera looking down (z_cam = -y_world), image x = world x, image y = world z.
_R_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _rot(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues: (..., 3) axis-angle -> (..., 3, 3)."""
    a = np.asarray(axis_angle, dtype=np.float64)
    th = np.linalg.norm(a, axis=-1, keepdims=True)
    k = a / np.where(th > 0, th, 1.0)
    K = np.zeros(a.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    th = th[..., None]
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * (K @ K)


def _rigid(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, t, 1.0
    return T


def toy_rig(rng: np.random.Generator, width: int = 128, height: int = 128) -> dict[str, Any]:
    """Cameras (``KannalaBrandt``, float64) and ``T_middle_<view>`` of a stereo rig 8 cm wide."""
    from egogeom.cameras.kannala_brandt import KannalaBrandt

    cams, rig = {}, {}
    for v, side in zip(layout.VIEWS, (-1.0, 1.0), strict=True):
        f = width / 3.2 * (1 + 0.05 * rng.standard_normal())
        K = np.array(
            [
                [f, 0.0, (width - 1) / 2 + rng.normal(0, 1)],
                [0.0, f * 1.01, (height - 1) / 2 + rng.normal(0, 1)],
                [0, 0, 1],
            ]
        )
        d = rng.uniform(-0.02, 0.02, 4)
        cams[v] = KannalaBrandt.from_K_d(torch.from_numpy(K), torch.from_numpy(d), width, height)
        rig[v] = _rigid(
            _rot(np.array([0.1, side * 0.15, 0.02]) + rng.normal(0, 0.01, 3)),
            np.array([side * 0.04, 0.0, 0.02]),
        )
    return {"cameras": cams, "T_middle_cam": rig}


def toy_action(
    rng: np.random.Generator,
    rig: dict[str, Any],
    n_frames: int,
    n_joints: int = 69,
    dtype: Any = np.float32,
) -> dict[str, Any]:
    """Arrays for :func:`egogeom.io.write_action`, mutually consistent (see module docstring)."""
    n, J = n_frames, n_joints
    t = np.arange(n) / 30.0
    head = np.stack([0.3 * np.sin(t), 1.6 + 0.02 * np.sin(3 * t), 0.3 * np.cos(t)], -1)
    R_wm = _rot(rng.normal(0, 0.15, (n, 3))) @ _R_DOWN
    T_wm = _rigid(R_wm, head)
    # joints: a cloud below the head, 0.1-1.6 m down, within +-0.45 m horizontally
    off = np.stack(
        [
            rng.uniform(-0.45, 0.45, (n, J)),
            rng.uniform(-1.6, -0.1, (n, J)),
            rng.uniform(-0.45, 0.45, (n, J)),
        ],
        -1,
    )
    joints = (head[:, None] + off).astype(dtype)
    poses, tracked, j2d, jcc, masks = {}, {}, {}, {}, {}
    drift = _rigid(_rot(rng.normal(0, 0.005, (n, 3))), rng.normal(0, 0.01, (n, 3)))
    poses[layout.MIDDLE] = T_wm.astype(dtype)
    tracked[layout.MIDDLE] = (drift @ T_wm).astype(dtype)
    for v in layout.VIEWS:
        T_wc = (T_wm @ rig["T_middle_cam"][v]).astype(dtype)
        poses[v] = T_wc
        tracked[v] = (drift @ T_wm @ rig["T_middle_cam"][v]).astype(dtype)
        # what a reader recomputes: inv(T_world_cam) @ p in float64 from the stored (rounded) values
        T = T_wc.astype(np.float64)
        pc = np.einsum("nji,nkj->nki", T[:, :3, :3], joints.astype(np.float64) - T[:, None, :3, 3])
        uv, valid = rig["cameras"][v].project(torch.from_numpy(pc))
        jcc[v] = pc.astype(dtype)
        j2d[v] = uv.numpy().astype(np.float64)
        masks[v] = valid.numpy() & (rng.random((n, J)) < 0.8)
    return {
        "joints_3d": joints,
        "joints_2d": j2d,
        "joints_cam": jcc,
        "masks": masks,
        "poses": poses,
        "on_device_poses": tracked,
    }


def toy_images(
    rng: np.random.Generator, n_frames: int, width: int, height: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Smooth random (left, right) RGB frames (smooth so that JPEG keeps them close)."""
    yy, xx = np.mgrid[0:height, 0:width] / max(width, height)
    out = []
    for i in range(n_frames):
        pair = []
        for _ in layout.VIEWS:
            ph = rng.uniform(0, 2 * np.pi, 3)
            img = 127.5 + 100 * np.sin(6 * xx[..., None] + 4 * yy[..., None] + ph + 0.1 * i)
            pair.append(img.astype(np.uint8))
        out.append((pair[0], pair[1]))
    return out


def write_toy_dataset(
    root: Path | str,
    sequences: Sequence[str] = ("actor00_seq1", "actor01_seq1"),
    actions: Sequence[str] = ("walk", "jump"),
    n_frames: int = 12,
    image_size: tuple[int, int] | None = (64, 48),
    seed: int = 0,
    jpeg_quality: int = 95,
    dtype: Any = np.float32,
) -> dict[tuple[str, str], dict[str, Any]]:
    """Writes a toy dataset; returns the arrays written per ``(sequence, action)``.

    ``image_size=None`` writes no JPEGs (the intrinsics JSON then carries the size: 128 x 128).
    """
    rng = np.random.default_rng(seed)
    W, H = image_size if image_size is not None else (128, 128)
    written = {}
    for s in sequences:
        rig = toy_rig(rng, W, H)
        write_sequence_meta(root, s, rig["cameras"], rig["T_middle_cam"], FRAME69.to_index_tree())
        for a in actions:
            arrays = toy_action(rng, rig, n_frames, len(FRAME69), dtype)
            imgs = toy_images(rng, n_frames, W, H) if image_size is not None else None
            write_action(root, s, a, images=imgs, jpeg_quality=jpeg_quality, **arrays)
            written[(s, a)] = {**arrays, "images": imgs, "rig": rig}
    return written
