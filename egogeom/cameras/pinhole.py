"""Pinhole camera (no distortion): u = fx x / z + cx, v = fy y / z + cy."""

from __future__ import annotations

import dataclasses
import math

import torch
from torch import Tensor

from egogeom.cameras.base import CameraModel, FocalIntrinsics, register_model

__all__ = ["Pinhole"]

# Points closer than this to the z = 0 plane (relative to their distance) are invalid.
_MIN_Z = 1e-9


@register_model
@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class Pinhole(FocalIntrinsics, CameraModel):
    """Ideal perspective camera; valid for points strictly in front (z > 0)."""

    fx: Tensor
    fy: Tensor
    cx: Tensor
    cy: Tensor
    width: int
    height: int

    model = "pinhole"

    def _validate_params(self) -> None:
        if not bool((self.fx > 0).all() and (self.fy > 0).all()):
            raise ValueError("Pinhole: focal lengths fx, fy must be positive")

    @property
    def K(self) -> Tensor:
        """``(*batch, 3, 3)`` intrinsic matrix."""
        z, o = torch.zeros_like(self.fx), torch.ones_like(self.fx)
        rows = [
            torch.stack([self.fx, z, self.cx], -1),
            torch.stack([z, self.fy, self.cy], -1),
            torch.stack([z, z, o], -1),
        ]
        return torch.stack(rows, -2)

    @property
    def theta_max(self) -> Tensor:
        return torch.full_like(self.fx, math.pi / 2)

    def _project(self, points: Tensor) -> tuple[Tensor, Tensor]:
        x, y, z = points.unbind(-1)
        valid = z > _MIN_Z * points.norm(dim=-1)
        zs = torch.where(valid, z, torch.ones_like(z))
        fx, fy, cx, cy = (p[..., None] for p in (self.fx, self.fy, self.cx, self.cy))
        uv = torch.stack([fx * x / zs + cx, fy * y / zs + cy], -1)
        return torch.where(valid[..., None], uv, torch.zeros_like(uv)), valid

    def _unproject(self, uv: Tensor) -> tuple[Tensor, Tensor]:
        fx, fy, cx, cy = (p[..., None] for p in (self.fx, self.fy, self.cx, self.cy))
        mx = (uv[..., 0] - cx) / fx
        my = (uv[..., 1] - cy) / fy
        rays = torch.stack([mx, my, torch.ones_like(mx)], -1)
        rays = rays / rays.norm(dim=-1, keepdim=True)
        return rays, torch.isfinite(rays).all(-1)
