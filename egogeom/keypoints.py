"""2.5D keypoints to 3D: soft-argmax heatmaps, integrated depth maps, camera unprojection.

The FRAME backbone (paper Sec. 4.1) predicts, per view and joint ``i``, a heatmap ``H_i`` and a
depth map ``D_i`` on the stride-16 feature grid. This module turns them into 3D joints:

1. ``P_i = softmax(beta_i * H_i)`` over the ``h * w`` cells (``beta_i``: a per-joint temperature,
   learnable in :class:`LearnableSoftArgmax`);
2. ``(x_i, y_i) = sum_cells P_i * (column, row)``: the soft-argmax, in feature-cell units;
3. ``(u_i, v_i)``: those cell coordinates mapped to image pixels with the cell-centre convention
   of :func:`cells_to_pixels`;
4. ``d_i = sum_cells D_i * P_i``: the expected depth (:func:`integrate_depth`);
5. the 3D joint ``camera.unproject_depth((u_i, v_i), d_i)``: no geometry lives here, every camera
   model of :mod:`egogeom.cameras` (fisheye past 90 degrees included) works unchanged.

Everything is differentiable in the heatmaps, the depth maps and the temperatures. See
``docs/keypoints.md`` for the derivations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor, nn

from egogeom._checks import as_tensor, check_floating, check_same_device
from egogeom.cameras.base import CameraModel, DepthKind

__all__ = [
    "Keypoints25D",
    "LearnableSoftArgmax",
    "Unproject25D",
    "cells_to_pixels",
    "integrate_depth",
    "pixels_to_cells",
    "pixels_to_grid",
    "soft_argmax",
    "unproject_25d",
    "unproject_cells",
]


class Keypoints25D(NamedTuple):
    """Result of :func:`unproject_25d`.

    Attributes:
        points: ``(..., J, 3)`` joints in the camera frame (metres), the camera's dtype.
        uv: ``(..., J, 2)`` soft-argmax joint positions in image pixels (OpenCV convention).
        depth: ``(..., J)`` integrated depths (range or z, as requested).
        valid: ``(..., J)`` bool: the camera back-projects ``uv`` validly (image circle, and z > 0
            for ``depth_kind="z"``) and the depth is positive.
        probs: ``(..., J, h, w)`` the soft-argmax distributions the joints were read from (for
            losses on the maps without a second softmax).
    """

    points: Tensor
    uv: Tensor
    depth: Tensor
    valid: Tensor
    probs: Tensor | None = None


# ---------------------------------------------------------------------------------- validation
def _check_maps(name: str, maps: Tensor) -> None:
    """Heatmap-like tensors are floating ``(..., J, h, w)``."""
    check_floating(name, maps)
    if maps.ndim < 3:
        raise ValueError(f"{name}: expected shape (..., J, h, w), got {tuple(maps.shape)}")
    if maps.shape[-1] == 0 or maps.shape[-2] == 0:
        raise ValueError(f"{name}: expected maps of at least one cell, got {tuple(maps.shape)}")


def _check_like(name: str, maps: Tensor, ref_name: str, ref: Tensor) -> torch.Size:
    """``maps`` matches ``ref``'s (J, h, w) and broadcasts with its leading dims; returns those."""
    _check_maps(name, maps)
    if maps.shape[-3:] != ref.shape[-3:]:
        jhw = ", ".join(map(str, ref.shape[-3:]))
        raise ValueError(
            f"{name}: expected shape (..., J, h, w) = (..., {jhw}) like {ref_name}, "
            f"got {tuple(maps.shape)}"
        )
    try:
        return torch.broadcast_shapes(maps.shape[:-3], ref.shape[:-3])
    except RuntimeError as err:
        raise ValueError(
            f"{name}: leading dims {tuple(maps.shape[:-3])} do not broadcast with {ref_name}' "
            f"{tuple(ref.shape[:-3])}"
        ) from err


def _check_joints(heatmaps: Tensor, num_joints: int) -> None:
    _check_maps("heatmaps", heatmaps)
    if heatmaps.shape[-3] != num_joints:
        raise ValueError(
            f"heatmaps: expected shape (..., J={num_joints}, h, w), got {tuple(heatmaps.shape)}"
        )


def _size2(name: str, size: Sequence[float]) -> tuple[float, float]:
    """A (width, height) pair of positive finite numbers."""
    if isinstance(size, Tensor) or not isinstance(size, Sequence) or len(size) != 2:
        raise TypeError(f"{name}: expected a (width, height) pair of numbers, got {size!r}")
    out = []
    for v in size:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ValueError(
                f"{name}: expected positive finite (width, height), got {tuple(size)!r}"
            )
        out.append(float(v))
    return out[0], out[1]


def _as_beta(beta: float | Tensor, heatmaps: Tensor) -> Tensor:
    """The temperature as a tensor broadcasting against ``heatmaps.shape[:-2]`` = (..., J).

    A number must be finite (``inf`` is a hard argmax, whose softmax is NaN); a tensor is a
    model's (learnable) state and is not checked: that would sync the host and stop
    ``torch.compile`` from tracing the kernel.
    """
    if isinstance(beta, (int, float)) and not math.isfinite(beta):
        raise ValueError(f"beta: expected a finite temperature, got {beta!r}")
    beta_t = as_tensor("beta", beta, dtype=heatmaps.dtype, device=heatmaps.device)
    lead = heatmaps.shape[:-2]
    try:
        torch.broadcast_shapes(beta_t.shape, lead)
    except RuntimeError as err:
        raise ValueError(
            f"beta: expected a scalar or shape (J,) = ({lead[-1]},) broadcasting against heatmaps' "
            f"(..., J) = {tuple(lead)}, got {tuple(beta_t.shape)}"
        ) from err
    return beta_t


# ---------------------------------------------------------------------------------- kernels
def soft_argmax(heatmaps: Tensor, beta: float | Tensor = 1.0) -> tuple[Tensor, Tensor]:
    """Softmax with temperature over each map's cells, then the expected cell coordinates.

    ``probs = softmax(beta * H)`` over the ``h * w`` cells, computed as
    ``softmax(beta * (H - ref))`` with ``ref`` the map's max (min where ``beta < 0``), which is
    the same distribution but keeps every logit <= 0, so huge logits give no inf/NaN.
    Coordinates are in feature-cell units with cell centres at integer positions: ``x`` is the
    column, ``y`` the row (map them to pixels with :func:`cells_to_pixels`).

    Args:
        heatmaps: ``(..., J, h, w)`` raw logits.
        beta: scalar or ``(J,)`` per-joint temperature (anything broadcasting against
            ``(..., J)``); larger is sharper.

    Returns:
        coords: ``(..., J, 2)`` expected (x, y) in cells, each within [0, w-1] x [0, h-1].
        probs: ``(..., J, h, w)`` the normalised distributions (sum 1 over the last two dims).
    """
    _check_maps("heatmaps", heatmaps)
    beta_t = _as_beta(beta, heatmaps)[..., None]  # (..., J, 1) against the flat cells
    h, w = heatmaps.shape[-2:]
    flat = heatmaps.flatten(-2)
    # softmax is shift invariant, so the shift may be detached (its gradient is exactly zero).
    ref = torch.where(
        beta_t >= 0, flat.amax(-1, keepdim=True), flat.amin(-1, keepdim=True)
    ).detach()
    # H - ref can overflow to -inf for logits near the dtype's limits; 0 * -inf would be NaN.
    finfo = torch.finfo(flat.dtype)
    shifted = (flat - ref).clamp(finfo.min, finfo.max)
    probs = torch.softmax(beta_t * shifted, dim=-1).unflatten(-1, (h, w))
    cols = torch.arange(w, dtype=probs.dtype, device=probs.device)
    rows = torch.arange(h, dtype=probs.dtype, device=probs.device)
    x = (probs.sum(-2) * cols).sum(-1)  # marginal over rows, then mean column
    y = (probs.sum(-1) * rows).sum(-1)
    return torch.stack([x, y], -1), probs


def cells_to_pixels(
    coords: Tensor, feature_size: Sequence[float], image_size: Sequence[float]
) -> Tensor:
    """Maps feature-cell coordinates to image pixels (OpenCV pixel centres).

    A map of ``w`` cells covering an image of width ``W`` has stride ``s = W / w``; cell ``j``
    covers the continuous pixel interval ``[j s - 0.5, (j + 1) s - 0.5]`` (the image spans
    ``[-0.5, W - 0.5]``), so its centre is ``u = (j + 0.5) s - 0.5``; likewise for rows.
    Example: 256 px and 16 cells, cell 0's centre is at pixel 7.5 (not 0, as ``u = j s`` gives).

    Args:
        coords: ``(..., 2)`` (x = column, y = row) in cells.
        feature_size: ``(w, h)`` feature-map width and height in cells (note the x, y order).
        image_size: ``(W, H)`` image width and height in pixels.

    Returns:
        ``(..., 2)`` pixels (u, v).
    """
    check_floating("coords", coords)
    if coords.ndim < 1 or coords.shape[-1] != 2:
        raise ValueError(f"coords: expected shape (..., 2), got {tuple(coords.shape)}")
    (w, h), (W, H) = _size2("feature_size", feature_size), _size2("image_size", image_size)
    stride = coords.new_tensor([W / w, H / h])
    return (coords + 0.5) * stride - 0.5


def pixels_to_cells(
    uv: Tensor, feature_size: Sequence[float], image_size: Sequence[float]
) -> Tensor:
    """Inverse of :func:`cells_to_pixels`: ``x = (u + 0.5) / s - 0.5``.

    Args:
        uv: ``(..., 2)`` pixels (u, v).
        feature_size: ``(w, h)`` in cells; image_size: ``(W, H)`` in pixels.

    Returns:
        ``(..., 2)`` cell coordinates (x, y).
    """
    check_floating("uv", uv)
    if uv.ndim < 1 or uv.shape[-1] != 2:
        raise ValueError(f"uv: expected shape (..., 2), got {tuple(uv.shape)}")
    (w, h), (W, H) = _size2("feature_size", feature_size), _size2("image_size", image_size)
    stride = uv.new_tensor([W / w, H / h])
    return (uv + 0.5) / stride - 0.5


def pixels_to_grid(uv: Tensor, width: int, height: int) -> Tensor:
    """``(..., 2)`` pixels -> ``torch.nn.functional.grid_sample`` coordinates.

    With ``align_corners=False`` the image spans ``[-1, 1]`` edge to edge, so pixel centres
    (integers, the convention of every egogeom camera) map to ``2 (u + 0.5) / W - 1``.
    """
    check_floating("uv", uv)
    if uv.ndim < 1 or uv.shape[-1] != 2:
        raise ValueError(f"uv: expected shape (..., 2), got {tuple(uv.shape)}")
    size = uv.new_tensor([width, height])
    return (uv + 0.5) / size * 2.0 - 1.0


def integrate_depth(depthmaps: Tensor, probs: Tensor) -> Tensor:
    """Expected depth under the soft-argmax distribution: ``d = sum_cells D * P``.

    Args:
        depthmaps: ``(..., J, h, w)`` per-cell depths (metres).
        probs: ``(..., J, h, w)`` distributions from :func:`soft_argmax`; leading dims broadcast.

    Returns:
        ``(..., J)`` depths.
    """
    _check_maps("probs", probs)
    _check_like("depthmaps", depthmaps, "probs", probs)
    return (depthmaps * probs).sum((-2, -1))


def unproject_25d(
    camera: CameraModel,
    heatmaps: Tensor,
    depthmaps: Tensor,
    beta: float | Tensor = 1.0,
    *,
    depth_kind: DepthKind = "range",
) -> Keypoints25D:
    """2.5D heatmaps and depth maps to 3D joints in the camera frame.

    The feature grid is taken to cover the camera's whole image (``camera.width`` x
    ``camera.height``), so the stride is ``W / w`` (16 for the FRAME backbone).

    Args:
        camera: any :class:`~egogeom.cameras.CameraModel`; its ``batch_shape`` broadcasts against
            the heatmaps' leading dims ``...`` (never against J), e.g. B cameras with (B, J, h, w).
        heatmaps: ``(..., J, h, w)`` raw logits.
        depthmaps: ``(..., J, h, w)`` per-cell depths; leading dims broadcast with the heatmaps'.
        beta: scalar or ``(J,)`` softmax temperature (see :func:`soft_argmax`).
        depth_kind: ``"range"`` (distance along the ray, any angle) or ``"z"`` (optical-axis
            coordinate, the FRAME reference code's convention; invalid at or past 90 degrees).

    Returns:
        :class:`Keypoints25D`: ``points (..., J, 3)``, ``uv (..., J, 2)``, ``depth (..., J)``,
        ``valid (..., J)``.
    """
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera: expected an egogeom CameraModel, got {type(camera).__name__}")
    if depth_kind not in ("range", "z"):
        raise ValueError(f"depth_kind: expected 'range' or 'z', got {depth_kind!r}")
    _check_maps("heatmaps", heatmaps)
    lead = _check_like("depthmaps", depthmaps, "heatmaps", heatmaps)
    try:
        torch.broadcast_shapes(tuple(camera.batch_shape), lead)
    except RuntimeError as err:
        raise ValueError(
            f"camera: batch_shape {tuple(camera.batch_shape)} does not broadcast with the maps' "
            f"leading dims {tuple(lead)} (maps are (..., J, h, w); cameras never broadcast "
            "against J)"
        ) from err
    check_same_device(
        heatmaps=heatmaps, depthmaps=depthmaps, camera=next(iter(camera.params().values()))
    )

    coords, probs = soft_argmax(heatmaps, beta)
    h, w = heatmaps.shape[-2:]
    uv = cells_to_pixels(coords, (w, h), (camera.width, camera.height))
    depth = integrate_depth(depthmaps, probs)
    points, valid = camera.unproject_depth(uv, depth, kind=depth_kind)
    # Every field gets the full broadcast shape (cameras x heatmaps x depth maps); views, no copies.
    batch = points.shape[:-1]
    # A non-positive range/z puts the joint behind the camera or at its centre.
    valid = (valid & (depth > 0)).expand(batch)
    return Keypoints25D(points, uv.expand(*batch, 2), depth.expand(batch), valid, probs)


def unproject_cells(
    camera: CameraModel,
    heatmaps: Tensor,
    depthmaps: Tensor,
    centres: Tensor,
    beta: float | Tensor = 1.0,
    *,
    depth_kind: DepthKind = "range",
) -> Keypoints25D:
    """2.5D maps over cells with arbitrary pixel centres to 3D joints in the camera frame.

    For token models whose cells are not a regular image grid (e.g. tangent-plane patches of a
    fisheye ViT): the joint's pixel is the probability-weighted mean of the cells' centre pixels,
    ``uv = sum_c p_c centre_c``, its depth ``sum_c p_c depth_c``, then ``camera.unproject_depth``.

    Args:
        camera: any :class:`~egogeom.cameras.CameraModel`, batch broadcasting with ``...``.
        heatmaps: ``(..., J, h, w)`` raw logits over the cells (row-major, like ``centres``).
        depthmaps: ``(..., J, h, w)`` per-cell depths.
        centres: ``(h * w, 2)`` or ``(h, w, 2)`` pixel centre of every cell.
        beta: scalar or ``(J,)`` softmax temperature (see :func:`soft_argmax`).
        depth_kind: ``"range"`` or ``"z"`` (see :func:`unproject_25d`).

    Returns:
        :class:`Keypoints25D` (``valid`` also requires a positive depth).
    """
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera: expected an egogeom CameraModel, got {type(camera).__name__}")
    _check_maps("heatmaps", heatmaps)
    _check_like("depthmaps", depthmaps, "heatmaps", heatmaps)
    h, w = heatmaps.shape[-2:]
    c = as_tensor("centres", centres)
    if c.shape not in ((h * w, 2), (h, w, 2)):
        raise ValueError(
            f"centres: expected shape ({h * w}, 2) or ({h}, {w}, 2) for {h} x {w} maps, "
            f"got {tuple(c.shape)}"
        )
    _, probs = soft_argmax(heatmaps, beta)
    uv = probs.flatten(-2) @ c.reshape(h * w, 2).to(probs.dtype)  # (..., J, 2)
    depth = integrate_depth(depthmaps, probs)
    points, valid = camera.unproject_depth(uv, depth, kind=depth_kind)
    return Keypoints25D(points, uv, depth, valid & (depth > 0), probs)


# ---------------------------------------------------------------------------------- modules
class LearnableSoftArgmax(nn.Module):
    """Soft-argmax with one learnable temperature per joint (the paper's LSA).

    The temperature is stored as ``log_beta`` so that ``beta = exp(log_beta)`` stays positive
    under any gradient step.

    Args:
        num_joints: J.
        init_beta: initial temperature, a positive scalar or J positive values.
    """

    def __init__(self, num_joints: int, init_beta: float | Sequence[float] | Tensor = 1.0) -> None:
        super().__init__()
        if isinstance(num_joints, bool) or not isinstance(num_joints, int) or num_joints <= 0:
            raise ValueError(f"num_joints: expected a positive integer, got {num_joints!r}")
        init = as_tensor("init_beta", init_beta, dtype=torch.get_default_dtype()).detach()
        if init.ndim > 1 or (init.ndim == 1 and init.shape[0] != num_joints):
            raise ValueError(
                f"init_beta: expected a scalar or shape ({num_joints},), got {tuple(init.shape)}"
            )
        if not bool(torch.isfinite(init).all() and (init > 0).all()):
            raise ValueError("init_beta: expected positive finite temperatures")
        self.num_joints = num_joints
        self.log_beta = nn.Parameter(init.log().expand(num_joints).clone())

    @property
    def beta(self) -> Tensor:
        """``(J,)`` the positive temperatures."""
        return self.log_beta.exp()

    def forward(self, heatmaps: Tensor) -> tuple[Tensor, Tensor]:
        """(..., J, h, w) heatmaps -> ``coords (..., J, 2)`` in cells, ``probs (..., J, h, w)``."""
        _check_joints(heatmaps, self.num_joints)
        return soft_argmax(heatmaps, self.beta.to(heatmaps.dtype))

    def extra_repr(self) -> str:
        return f"num_joints={self.num_joints}"


class Unproject25D(nn.Module):
    """:func:`unproject_25d` with a learnable per-joint temperature (:class:`LearnableSoftArgmax`).

    Args:
        num_joints: J; init_beta: initial temperature; depth_kind: ``"range"`` or ``"z"``.
    """

    def __init__(
        self,
        num_joints: int,
        init_beta: float | Sequence[float] | Tensor = 1.0,
        depth_kind: DepthKind = "range",
    ) -> None:
        super().__init__()
        if depth_kind not in ("range", "z"):
            raise ValueError(f"depth_kind: expected 'range' or 'z', got {depth_kind!r}")
        self.soft_argmax = LearnableSoftArgmax(num_joints, init_beta)
        self.depth_kind: DepthKind = depth_kind

    def forward(self, camera: CameraModel, heatmaps: Tensor, depthmaps: Tensor) -> Keypoints25D:
        """See :func:`unproject_25d`; the temperature is this module's."""
        _check_joints(heatmaps, self.soft_argmax.num_joints)
        beta = self.soft_argmax.beta.to(heatmaps.dtype)
        return unproject_25d(camera, heatmaps, depthmaps, beta, depth_kind=self.depth_kind)

    def extra_repr(self) -> str:
        return f"depth_kind={self.depth_kind!r}"
