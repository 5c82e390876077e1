"""The rays of a camera's pixels: every pixel inside the image circle gets the ray the egogeom
camera model unprojects it to (``pixel_rays()``), so rendered images and ``project``-ed joints
agree exactly (:func:`camera_rays`)."""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import numpy as np
import torch

from egogeom.cameras.base import CameraModel
from egogeom.synth.shapes import RayTiles

__all__ = ["CameraRays", "camera_rays"]


@dataclasses.dataclass(frozen=True, eq=False)
class CameraRays:
    """The unit rays (camera frame) of the pixels inside a camera's image circle.

    Attributes:
        rays: ``(P, 3)`` float64 unit rays of the valid pixels, row-major pixel order.
        index: ``(P,)`` flat pixel index (row * width + column) of each ray.
        angle: ``(P,)`` angle of each ray to the optical axis (radians).
        spacing: ``(P,)`` angle between the ray and its neighbour one pixel away (radians): the
            pixel's angular size, for texture anti-aliasing.
        width, height: image size.
    """

    rays: np.ndarray
    index: np.ndarray
    angle: np.ndarray
    spacing: np.ndarray
    width: int
    height: int

    @property
    def mask(self) -> np.ndarray:
        """``(H, W)`` bool image-circle mask."""
        m = np.zeros(self.width * self.height, dtype=bool)
        m[self.index] = True
        return m.reshape(self.height, self.width)

    def vignette(self, strength: float) -> np.ndarray:
        """(P,) float32 brightness factor ``1 - strength (angle / max angle)^2`` per ray."""
        cache = self.__dict__.setdefault("_vignette", {})
        if strength not in cache:
            top = max(float(self.angle.max(initial=0.0)), 1e-9)
            cache[strength] = (1.0 - strength * (self.angle / top) ** 2).astype(np.float32)
        return cache[strength]

    @property
    def tile_size(self) -> int:
        """Side (pixels) of the tiles the rays are culled in (about 24 tiles across)."""
        return max(4, int(round(self.width / 24)))

    @functools.cached_property
    def tiles(self) -> Any:
        """The rays grouped in :attr:`tile_size` pixel tiles (camera frame), see
        :class:`~egogeom.synth.shapes.RayTiles`."""
        return RayTiles.pixel_tiles(self.rays, self.index, self.width, self.tile_size)


def camera_rays(camera: CameraModel, max_angle: float = math.pi) -> CameraRays:
    """Rays of an unbatched ``camera``'s pixel centres that are valid and within ``max_angle``.

    The rays are the camera model's own ``pixel_rays()`` (exact agreement with ``project``).
    """
    if len(camera.batch_shape) != 0:
        raise ValueError(
            "camera_rays: expected an unbatched camera, "
            f"got batch_shape {tuple(camera.batch_shape)}"
        )
    rays_t, valid = camera.pixel_rays()
    rays = rays_t.detach().to(torch.float64).reshape(-1, 3).cpu().numpy()
    angle = np.arccos(np.clip(rays[:, 2], -1.0, 1.0))
    ok = valid.reshape(-1).cpu().numpy() & (angle <= max_angle)
    index = np.flatnonzero(ok)
    # angular pixel size: the larger of the steps to the next pixel along u and along v (toward
    # whichever neighbour is inside the image circle)
    grid = camera.pixel_grid()
    base = rays[index]

    def step(du: float, dv: float) -> tuple[np.ndarray, np.ndarray]:
        nb_t, ok_nb = camera.unproject(grid + torch.tensor([du, dv], dtype=grid.dtype))
        nb = nb_t.detach().to(torch.float64).cpu().numpy()[index]
        return np.arccos(np.clip(np.einsum("ij,ij->i", nb, base), -1.0, 1.0)), ok_nb.cpu().numpy()[
            index
        ]

    steps = []
    for du, dv in ((1.0, 0.0), (0.0, 1.0)):
        fwd, ok_f = step(du, dv)
        back, _ = step(-du, -dv)
        steps.append(np.where(ok_f, fwd, back))
    spacing = np.maximum(*steps)
    return CameraRays(
        rays=rays[index],
        index=index,
        angle=angle[index],
        spacing=spacing,
        width=camera.width,
        height=camera.height,
    )
