"""FisheyeViT-style front end: ViT tokens from patches resampled on undistorted tangent planes.

A fisheye image is split into ``g x g`` tokens whose centres lie on the usual ViT pixel grid
(cell centres of a ``g x g`` partition of the image). Each centre pixel is back-projected with the
camera (``camera.unproject``) to its ray ``d``; the token's patch is a ``P x P`` grid on the plane
tangent to the unit sphere at ``d``, spanning the angle between ``d`` and the ray half a cell to
the right, so neighbouring patches tile the view. Every patch point is projected back with the
camera (``camera.project``) and the image is bilinearly sampled there (``grid_sample``): patches
are perspective (undistorted) views whatever the lens, and the camera model is only used as a
library. Tokens whose centre is outside the image circle are masked.

The tangent basis ``(e1, e2)`` is the image of the camera's x and y axes under the smallest
rotation taking the optical axis z to ``d`` (``egogeom.se3.exp_so3``), so the patch at the image
centre is the upright image; it is well defined for every ray except straight backwards.

A small pre-norm transformer encoder mixes the tokens (position: a learned index embedding plus a
linear embedding of the centre ray); a linear head gives, per token and joint, a heatmap logit
and a depth. The 2.5D step is the model's: softmax over the tokens, expected centre pixel and
depth, ``camera.unproject_depth`` (see :mod:`egogeom_models.models.egowholebody`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from egogeom import se3
from egogeom.cameras.base import CameraModel
from egogeom.keypoints import pixels_to_grid
from egogeom_models.nn.precision import full_precision

__all__ = [
    "FisheyeViTConfig",
    "FisheyeViT",
    "FisheyeViTOutput",
    "PatchGrid",
    "tangent_patch_grid",
    "sample_patches",
]


class PatchGrid(NamedTuple):
    """Output of :func:`tangent_patch_grid` (``N = g * g`` tokens in row-major order).

    Attributes:
        uv: ``(*batch, N, P, P, 2)`` pixels where each patch point projects.
        valid: ``(*batch, N, P, P)`` the projection is valid.
        centre_uv: ``(N, 2)`` the token centres on the pixel grid (shared by the batch).
        centre_rays: ``(*batch, N, 3)`` their unit rays.
        centre_valid: ``(*batch, N)`` the centre back-projects validly (inside the image circle).
        tangent: ``(*batch, N, P, P, 3)`` the patch points on the tangent planes (unit distance).
    """

    uv: Tensor
    valid: Tensor
    centre_uv: Tensor
    centre_rays: Tensor
    centre_valid: Tensor
    tangent: Tensor


def _angle(a: Tensor, b: Tensor) -> Tensor:
    """Angle between unit vectors, stable at 0 and pi (atan2 of |a x b| and a . b)."""
    c = torch.linalg.cross(a, b, dim=-1)
    s2 = c.square().sum(-1)
    s = torch.where(s2 > 0, s2.clamp_min(1e-30).sqrt(), torch.zeros_like(s2))
    return torch.atan2(s, (a * b).sum(-1))


def _tangent_basis(d: Tensor) -> tuple[Tensor, Tensor]:
    """Images of x and y under the smallest rotation z -> d: ``(..., 3)`` each."""
    axis = torch.stack([-d[..., 1], d[..., 0], torch.zeros_like(d[..., 0])], -1)  # z x d
    s2 = axis.square().sum(-1, keepdim=True)
    s = torch.where(s2 > 0, s2.clamp_min(1e-30).sqrt(), torch.zeros_like(s2))
    ang = torch.atan2(s, d[..., 2:3])
    # omega = axis / |axis| * angle; angle / sin -> 1 at the optical axis (double where).
    safe_s = torch.where(s > 1e-12, s, torch.ones_like(s))
    ratio = torch.where(s > 1e-12, ang / safe_s, torch.ones_like(s))
    R = se3.exp_so3(axis * ratio)
    return R[..., :, 0], R[..., :, 1]


def tangent_patch_grid(camera: CameraModel, grid: int, patch: int) -> PatchGrid:
    """Sampling grid of ``grid x grid`` tangent-plane patches of ``patch x patch`` points.

    Args:
        camera: any egogeom camera, batch shape ``batch``.
        grid: g, tokens per side; patch: P, samples per patch side.

    Returns:
        :class:`PatchGrid`.
    """
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera: expected an egogeom CameraModel, got {type(camera).__name__}")
    for n, v in (("grid", grid), ("patch", patch)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{n}: expected a positive integer, got {v!r}")
    dt, dev = camera.dtype, camera.device
    W, H = camera.width, camera.height
    su, sv = W / grid, H / grid
    k = torch.arange(grid, dtype=dt, device=dev)
    cu, cv = (k + 0.5) * su - 0.5, (k + 0.5) * sv - 0.5  # cell centres (pixel-centre convention)
    centre_uv = torch.stack(torch.meshgrid(cu, cv, indexing="xy"), -1).reshape(-1, 2)  # (N, 2)
    rays, c_valid = camera.unproject(centre_uv)
    right = centre_uv + centre_uv.new_tensor([0.5 * su, 0.0])
    left = centre_uv - centre_uv.new_tensor([0.5 * su, 0.0])
    r_rays, r_valid = camera.unproject(right)
    l_rays, _ = camera.unproject(left)
    # Half the angular cell width; mirrored to the left where the right edge leaves the circle.
    half = torch.where(r_valid, _angle(rays, r_rays), _angle(rays, l_rays))
    half = half.clamp(1e-4, 1.4)  # a tangent plane covers less than 180 degrees
    e1, e2 = _tangent_basis(rays)
    t = (torch.arange(patch, dtype=dt, device=dev) + 0.5) / patch * 2.0 - 1.0  # (P,)
    scale = torch.tan(half)[..., None, None, None]  # (..., N, 1, 1, 1)
    ty, tx = torch.meshgrid(t, t, indexing="ij")  # rows = e2 (down), columns = e1 (right)
    pts = (
        rays[..., None, None, :]
        + scale * tx[..., None] * e1[..., None, None, :]
        + scale * ty[..., None] * e2[..., None, None, :]
    )  # (..., N, P, P, 3)
    flat = pts.flatten(-4, -2)
    uv, valid = camera.project(flat)
    shape = pts.shape[:-1]
    return PatchGrid(uv.reshape(*shape, 2), valid.reshape(shape), centre_uv, rays, c_valid, pts)


def sample_patches(images: Tensor, uv: Tensor, valid: Tensor) -> Tensor:
    """Bilinear samples of ``images (B, C, H, W)`` at pixels ``uv (B, N, P, P, 2)``.

    Pixel (u, v) maps to ``grid_sample``'s ``align_corners=False`` coordinates
    ``(2 (u + 0.5) / W - 1, 2 (v + 0.5) / H - 1)``; invalid or outside points read 0.

    Returns:
        ``(B, N, C, P, P)``.
    """
    if images.ndim != 4:
        raise ValueError(f"images: expected shape (B, C, H, W), got {tuple(images.shape)}")
    if uv.ndim != 5 or uv.shape[-1] != 2 or uv.shape[0] != images.shape[0]:
        raise ValueError(
            f"uv: expected shape (B={images.shape[0]}, N, P, P, 2), got {tuple(uv.shape)}"
        )
    B, C, H, W = images.shape
    _, N, P, Q, _ = uv.shape
    g = pixels_to_grid(uv, W, H)
    g = torch.where(valid[..., None], g, torch.full_like(g, -4.0))  # far outside: zero padding
    g = g.to(images.dtype).reshape(B, N * P, Q, 2)
    out = F.grid_sample(images, g, mode="bilinear", padding_mode="zeros", align_corners=False)
    return out.reshape(B, C, N, P, Q).permute(0, 2, 1, 3, 4)


@dataclasses.dataclass(frozen=True)
class FisheyeViTConfig:
    """FisheyeViT front end.

    Attributes:
        grid: tokens per image side (g); patch: samples per tangent patch side (P).
        dim: token width; depth: encoder layers; heads: attention heads; mlp_ratio: FFN width / dim.
    """

    grid: int = 8
    patch: int = 16
    dim: int = 192
    depth: int = 4
    heads: int = 4
    mlp_ratio: float = 2.0


class FisheyeViTOutput(NamedTuple):
    """``heatmaps``/``depthmaps`` ``(B, J, g, g)`` on the token grid, masked logits for tokens
    outside the image circle; ``grid`` the :class:`PatchGrid` used."""

    heatmaps: Tensor
    depthmaps: Tensor
    grid: PatchGrid


class FisheyeViT(nn.Module):
    """``images (B, 3, H, W)`` + cameras (batch (B,)) -> per-token heatmaps and depths.

    Args:
        config: :class:`FisheyeViTConfig`; num_joints: J; depth_init: initial depth (metres).
    """

    def __init__(self, config: FisheyeViTConfig, num_joints: int, depth_init: float = 1.0) -> None:
        super().__init__()
        c = config
        if c.dim % c.heads:
            raise ValueError(f"dim: {c.dim} must be a multiple of heads {c.heads}")
        self.config, self.num_joints, self.depth_init = c, num_joints, float(depth_init)
        n = c.grid * c.grid
        self.embed = nn.Linear(3 * c.patch * c.patch, c.dim)
        self.index_embed = nn.Parameter(torch.zeros(n, c.dim))
        nn.init.normal_(self.index_embed, std=0.02)
        self.ray_embed = nn.Linear(3, c.dim)
        layer = nn.TransformerEncoderLayer(
            c.dim, c.heads, int(c.dim * c.mlp_ratio), dropout=0.0, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, c.depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(c.dim)
        self.out = nn.Linear(c.dim, 2 * num_joints)
        nn.init.normal_(self.out.weight, std=1e-3)
        nn.init.zeros_(self.out.bias)

    def forward(self, images: Tensor, camera: CameraModel) -> FisheyeViTOutput:
        c = self.config
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images: expected shape (B, 3, H, W), got {tuple(images.shape)}")
        if (camera.width, camera.height) != (images.shape[-1], images.shape[-2]):
            raise ValueError(
                f"camera: image size {camera.width}x{camera.height} differs from the images' "
                f"{images.shape[-1]}x{images.shape[-2]}"
            )
        # the sampling grid depends on calibration only; camera math in the camera's dtype
        with torch.no_grad(), full_precision(images.device):
            pg = tangent_patch_grid(camera, c.grid, c.patch)
        B = images.shape[0]
        uv = pg.uv.expand(B, *pg.uv.shape[-4:])
        valid = pg.valid.expand(B, *pg.valid.shape[-3:])
        rays = pg.centre_rays.expand(B, -1, -1).to(images.dtype)
        tok_valid = pg.centre_valid.expand(B, -1)
        patches = sample_patches(images, uv, valid)  # (B, N, 3, P, P)
        x = self.embed(patches.flatten(2)) + self.index_embed + self.ray_embed(rays)
        x = self.encoder(x, src_key_padding_mask=~tok_valid)
        y = self.out(self.norm(x))  # (B, N, 2J)
        g = c.grid
        y = y.transpose(1, 2).reshape(B, 2, self.num_joints, g, g)
        mask = tok_valid.reshape(B, 1, g, g)
        heat = torch.where(mask, y[:, 0], torch.full_like(y[:, 0], -1e4))
        return FisheyeViTOutput(heat, y[:, 1] + self.depth_init, pg)
