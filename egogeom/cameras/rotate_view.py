"""The image a camera would have taken turned about its own centre, through any camera model.

Turning a camera about its optical centre changes which ray every pixel sees but not what lies
along the rays, so the new image is an exact resampling of the old one, for any lens: pixel
``p'`` of the turned camera sees the ray ``r' = unproject(p')`` in its own frame, that is
``R r'`` in the original frame (``R`` is the turned camera's orientation in the original one,
``T_cam_turned = [R | 0]``), and takes the colour of ``project(R r')`` in the original image.
A point ``X`` of the original camera frame has coordinates ``X' = R^T X`` in the turned one.

With a roll about the optical axis this is the fisheye-exact form of "rotate the image": for a
radially symmetric lens it is the plain image rotation about the principal point, and for any
other lens (an off-centre principal point, fx != fy, a tilted or decentred model) it stays exact
where an image rotation is not. Pixels whose ray leaves the original image's domain are marked
invalid (they see nothing the original saw).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from egogeom._checks import check_floating, check_trailing
from egogeom.cameras.base import CameraModel

__all__ = ["rotated_view_grid", "rotate_view", "roll_rotation"]


def roll_rotation(angle: Tensor) -> Tensor:
    """``(...)`` angles (rad) -> ``(..., 3, 3)`` rotations about the optical axis +z."""
    check_floating("angle", angle)
    c, s = torch.cos(angle), torch.sin(angle)
    z, o = torch.zeros_like(angle), torch.ones_like(angle)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).unflatten(-1, (3, 3))


def rotated_view_grid(camera: CameraModel, R: Tensor) -> tuple[Tensor, Tensor]:
    """Where each pixel of the turned camera's image comes from in the original image.

    Args:
        camera: any :class:`CameraModel`, batch shape ``(...)`` (or broadcasting with R's).
        R: ``(..., 3, 3)`` orientation of the turned camera in the original camera's frame.

    Returns:
        uv: ``(..., H, W, 2)`` source pixels (u, v) in the original image.
        valid: ``(..., H, W)`` the pixel is in the lens's domain and its ray projects validly
            into the original image.
    """
    if not isinstance(camera, CameraModel):
        raise TypeError(f"camera: expected an egogeom CameraModel, got {type(camera).__name__}")
    check_floating("R", R)
    check_trailing("R", R, (3, 3))
    W, H = camera.width, camera.height
    dtype, device = camera.dtype, R.device
    ys, xs = torch.meshgrid(
        torch.arange(H, dtype=dtype, device=device),
        torch.arange(W, dtype=dtype, device=device),
        indexing="ij",
    )
    pixels = torch.stack([xs, ys], -1).reshape(H * W, 2)
    lead = torch.broadcast_shapes(tuple(camera.batch_shape), tuple(R.shape[:-2]))
    rays, ok = camera.unproject(pixels.expand(*lead, H * W, 2))  # (..., N, 3) turned frame
    source = torch.einsum("...ij,...nj->...ni", R.to(dtype), rays)  # in the original frame
    uv, ok_src = camera.project(source)
    return uv.unflatten(-2, (H, W)), (ok & ok_src).unflatten(-1, (H, W))


def rotate_view(
    images: Tensor, camera: CameraModel, R: Tensor, mode: str = "bilinear"
) -> tuple[Tensor, Tensor]:
    """Resamples ``images`` into the view of the camera turned by ``R`` (module docstring).

    Args:
        images: ``(..., C, H, W)`` float images of ``camera`` (its width and height).
        camera: the camera that took them, batch shape broadcasting with ``(...)``.
        R: ``(..., 3, 3)`` the turned camera's orientation in the original camera's frame.
        mode: ``grid_sample`` interpolation (``"bilinear"`` or ``"nearest"``).

    Returns:
        images: ``(..., C, H, W)`` the turned view, 0 where ``valid`` is False.
        valid: ``(..., H, W)`` see :func:`rotated_view_grid`.
    """
    check_floating("images", images)
    if images.ndim < 3 or tuple(images.shape[-2:]) != (camera.height, camera.width):
        raise ValueError(
            f"images: expected shape (..., C, {camera.height}, {camera.width}) for a "
            f"{camera.width}x{camera.height} camera, got {tuple(images.shape)}"
        )
    uv, valid = rotated_view_grid(camera, R)
    lead = images.shape[:-3]
    uv = uv.expand(*lead, *uv.shape[-3:])
    valid = valid.expand(*lead, *valid.shape[-2:])
    C, H, W = images.shape[-3:]
    size = uv.new_tensor([W, H])
    grid = ((uv + 0.5) / size * 2.0 - 1.0).to(images.dtype)  # pixel centres, align_corners=False
    flat = images.reshape(-1, C, H, W)
    out = F.grid_sample(
        flat, grid.reshape(-1, H, W, 2), mode=mode, padding_mode="zeros", align_corners=False
    ).reshape(images.shape)
    return out * valid[..., None, :, :].to(out.dtype), valid
