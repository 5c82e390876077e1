"""Deformable stereo attention through egogeom fisheye cameras (``grid_sample``, no custom ops).

For every joint query q with a 3D anchor ``a_q`` (in a frame X) and every view v:

1. the anchor is expressed in the view's camera, ``p = T_cam_X[v] a_q``, and projected with the
   view's own egogeom camera, ``uv_qv, ok_qv = camera[v].project(p)`` (any fisheye model, exact
   past 90 degrees off-axis);
2. each head h samples ``P`` points ``uv_qv + delta_qvhp``, the offsets ``delta`` predicted from the
   query by a linear layer (in units of feature cells, so the same weights suit any input size);
3. a sample contributes only where the anchor projected validly and the sample lies inside the
   view's image rectangle (zero elsewhere: no features leak in from outside the field of view);
4. the samples are bilinear reads (``grid_sample``, ``align_corners=False``) of a per-head value
   projection of the view's feature map, weighted by attention weights predicted from the query
   and softmaxed jointly over the views and points of the head, summed, and projected out.

Pixels follow the camera convention (centre of pixel (i, j) at (u=j, v=i), the image spans
``[-0.5, W - 0.5]``); a feature map of size ``h x w`` covers the same rectangle, so its cell
(i, j) centre sits at pixel ``((j + 0.5) W / w - 0.5, (i + 0.5) H / h - 0.5)``.
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from egogeom import se3
from egogeom._checks import check_trailing
from egogeom.keypoints import pixels_to_grid

__all__ = [
    "anchor_pixels",
    "sample_views",
    "DeformableStereoAttention",
]


def anchor_pixels(anchors: Tensor, cameras: Any, T_cam_X: Tensor) -> tuple[Tensor, Tensor]:
    """Projects anchors of frame X into every view.

    Args:
        anchors: ``(B, Q, 3)`` points in X.
        cameras: egogeom camera batch of shape ``(B, V)`` (or ``(V,)``).
        T_cam_X: ``(B, V, 4, 4)`` transforms from X to each view's camera.

    Returns:
        uv: ``(B, V, Q, 2)`` pixels (finite placeholders where invalid);
        valid: ``(B, V, Q)`` bool, projection valid **and** inside the image rectangle.
    """
    check_trailing("anchors", anchors, (None, 3))
    check_trailing("T_cam_X", T_cam_X, (None, 4, 4))
    pts = se3.transform_points(T_cam_X, anchors[:, None])  # (B, V, Q, 3)
    uv, ok = cameras.project(pts)
    return uv, ok & cameras.in_image(uv)


def sample_views(features: Tensor, uv: Tensor, width: int, height: int) -> Tensor:
    """Bilinear reads of per-view feature maps at pixels (zero outside the map).

    Args:
        features: ``(B, V, C, h, w)`` maps covering a ``width x height`` image.
        uv: ``(B, V, N, 2)`` pixels of that image.

    Returns:
        ``(B, V, N, C)``.
    """
    B, V, C, h, w = features.shape
    grid = pixels_to_grid(uv.to(features.dtype), width, height).flatten(0, 1)[:, :, None]
    out = F.grid_sample(
        features.flatten(0, 1), grid, mode="bilinear", padding_mode="zeros", align_corners=False
    )  # (B*V, C, N, 1)
    return out[..., 0].transpose(1, 2).reshape(B, V, -1, C)


class DeformableStereoAttention(nn.Module):
    """Cross-attention of joint queries to multi-view features around their anchors' projections.

    Args:
        dim: query and feature width D (divisible by ``heads``).
        views: V.
        heads: attention heads (4 in EgoPoseFormer).
        points: sampling points per head and view (16 by default).
        init_radius: initial radius of the offsets' ring pattern, in feature cells.
    """

    def __init__(
        self, dim: int, views: int = 2, heads: int = 4, points: int = 16, init_radius: float = 2.0
    ) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim: {dim} is not divisible by heads={heads}")
        if views < 1 or points < 1:
            raise ValueError(f"views/points: expected positive counts, got {views}, {points}")
        self.dim, self.views, self.heads, self.points = dim, views, heads, points
        self.offsets = nn.Linear(dim, views * heads * points * 2)
        self.weights = nn.Linear(dim, heads * views * points)
        self.value = nn.Linear(dim, dim)
        self.out = nn.Linear(dim, dim)
        self._reset(init_radius)

    def _reset(self, radius: float) -> None:
        # Offsets start as rings of increasing radius, rotated per head (so heads look in
        # different directions), weights start uniform: the layer first averages a neighbourhood.
        nn.init.zeros_(self.offsets.weight)
        H, P, V = self.heads, self.points, self.views
        p = torch.arange(P, dtype=torch.float32)
        h = torch.arange(H, dtype=torch.float32)
        ang = 2 * math.pi * (p[None] / P) + math.pi * h[:, None] / H  # (H, P)
        rad = radius * (1 + (p % 4))[None] / 4
        ring = torch.stack([rad * ang.cos(), rad * ang.sin()], -1)  # (H, P, 2)
        with torch.no_grad():
            self.offsets.bias.copy_(ring.expand(V, H, P, 2).reshape(-1))
        nn.init.zeros_(self.weights.weight)
        nn.init.zeros_(self.weights.bias)
        nn.init.xavier_uniform_(self.value.weight)
        nn.init.zeros_(self.value.bias)
        nn.init.xavier_uniform_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def sampling_locations(
        self,
        query: Tensor,
        anchors: Tensor,
        cameras: Any,
        T_cam_X: Tensor,
        feature_size: tuple[int, int],
    ) -> tuple[Tensor, Tensor]:
        """``(B, V, Q, heads, P, 2)`` sampling pixels and their ``(B, V, Q, heads, P)`` validity.

        ``feature_size = (h, w)`` of the maps (offsets are in feature cells).
        """
        B, Q, _ = query.shape
        V, Hd, P = self.views, self.heads, self.points
        uv0, ok0 = anchor_pixels(anchors, cameras, T_cam_X)  # (B, V, Q, 2), (B, V, Q)
        if uv0.shape[1] != V:
            raise ValueError(f"cameras/T_cam_X: expected {V} views, got {uv0.shape[1]}")
        h, w = feature_size
        cell = uv0.new_tensor([cameras.width / w, cameras.height / h])
        off = self.offsets(query).view(B, Q, V, Hd, P, 2).permute(0, 2, 1, 3, 4, 5)
        loc = uv0[:, :, :, None, None] + off.to(uv0.dtype) * cell
        ok = ok0[:, :, :, None, None] & cameras.in_image(loc.flatten(3, 4)).view(B, V, Q, Hd, P)
        return loc, ok

    def forward(
        self, query: Tensor, anchors: Tensor, features: Tensor, cameras: Any, T_cam_X: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Attends from the queries to the views.

        Args:
            query: ``(B, Q, D)``.
            anchors: ``(B, Q, 3)`` anchors in X.
            features: ``(B, V, D, h, w)`` per-view maps covering the cameras' images.
            cameras: camera batch ``(B, V)``; T_cam_X: ``(B, V, 4, 4)``.

        Returns:
            ``(B, Q, D)`` attended features, the sampling pixels ``(B, V, Q, heads, P, 2)`` and
            their validity ``(B, V, Q, heads, P)``.
        """
        if features.ndim != 5 or features.shape[2] != self.dim:
            raise ValueError(
                f"features: expected shape (B, V, {self.dim}, h, w), got {tuple(features.shape)}"
            )
        B, Q, D = query.shape
        V, Hd, P = self.views, self.heads, self.points
        h, w = features.shape[-2:]
        loc, ok = self.sampling_locations(query, anchors, cameras, T_cam_X, (h, w))
        attn = self.weights(query).view(B, Q, Hd, V * P).softmax(-1).view(B, Q, Hd, V, P)
        attn = attn.permute(0, 3, 1, 2, 4) * ok.to(attn.dtype)  # (B, V, Q, Hd, P), zero if invalid
        dh = D // Hd
        value = self.value(features.permute(0, 1, 3, 4, 2))  # (B, V, h, w, D)
        value = value.view(B, V, h, w, Hd, dh).permute(0, 1, 4, 5, 2, 3)  # (B, V, Hd, dh, h, w)
        grid = pixels_to_grid(loc.to(value.dtype), cameras.width, cameras.height)
        grid = grid.permute(0, 1, 3, 2, 4, 5).reshape(B * V * Hd, Q, P, 2)
        sampled = F.grid_sample(
            value.reshape(B * V * Hd, dh, h, w),
            grid,
            mode="bilinear",
            padding_mode="zeros",
            align_corners=False,
        ).view(B, V, Hd, dh, Q, P)
        wgt = attn.permute(0, 1, 3, 2, 4)[:, :, :, None]  # (B, V, Hd, 1, Q, P)
        agg = (sampled * wgt).sum((1, 5))  # (B, Hd, dh, Q)
        return self.out(agg.permute(0, 3, 1, 2).reshape(B, Q, D)), loc, ok
