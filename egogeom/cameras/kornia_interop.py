"""Conversions between egogeom cameras and kornia's camera classes (kornia imported lazily).

kornia 0.9 models: ``kornia.sensors.camera.KannalaBrandtK3`` (params ``[fx, fy, cx, cy, k1..k4]``),
``kornia.sensors.camera.PinholeModel`` (``[fx, fy, cx, cy]``), both with batch shape () or (B,),
no skew and no angular limit; and ``kornia.geometry.camera.PinholeCamera`` ((B, 4, 4) intrinsics).
kornia routes both models through the z = 1 plane, so its KB camera mirrors points past 90 degrees;
egogeom's does not (see ``docs/cameras.md``).

Both directions keep the dtype and device of the tensors and are differentiable.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from egogeom.cameras.base import CameraModel
from egogeom.cameras.kannala_brandt import KannalaBrandt
from egogeom.cameras.pinhole import Pinhole

__all__ = [
    "to_kornia",
    "from_kornia",
    "kb_to_kornia",
    "kb_from_kornia",
    "pinhole_to_kornia",
    "pinhole_from_kornia",
]


def _image_size(camera: CameraModel) -> Any:
    from kornia.image import ImageSize

    return ImageSize(height=camera.height, width=camera.width)


def _check_batch(camera: CameraModel) -> None:
    if len(camera.batch_shape) > 1:
        raise ValueError(
            "to_kornia: kornia cameras hold batch shape () or (B,), "
            f"got {tuple(camera.batch_shape)}; "
            "reshape or index the camera first"
        )


def _unwrap(camera: Any) -> Any:
    # kornia.sensors.camera.CameraModel is a wrapper that forwards to its ``_model``.
    return getattr(camera, "_model", camera)


def _size_of(camera: Any) -> tuple[int, int]:
    w, h = camera.width, camera.height
    w = int(w.reshape(-1)[0].item()) if isinstance(w, Tensor) else int(w)
    h = int(h.reshape(-1)[0].item()) if isinstance(h, Tensor) else int(h)
    return w, h


def kb_to_kornia(camera: KannalaBrandt) -> Any:
    """``KannalaBrandt`` -> ``kornia.sensors.camera.KannalaBrandtK3``. Rejects skew != 0."""
    from kornia.sensors.camera import KannalaBrandtK3

    _check_batch(camera)
    if bool((camera.skew != 0).any()):
        raise ValueError("to_kornia: kornia's KannalaBrandtK3 has no skew term; got skew != 0")
    params = torch.cat(
        [torch.stack([camera.fx, camera.fy, camera.cx, camera.cy], -1), camera.k], -1
    )
    return KannalaBrandtK3(_image_size(camera), params)


def kb_from_kornia(camera: Any, theta_limit: Any = math.pi) -> KannalaBrandt:
    """kornia ``KannalaBrandtK3`` (or the ``CameraModel`` wrapping one) -> ``KannalaBrandt``."""
    from kornia.sensors.camera import KannalaBrandtK3

    cam = _unwrap(camera)
    if not isinstance(cam, KannalaBrandtK3):
        raise TypeError(f"from_kornia: expected kornia KannalaBrandtK3, got {type(cam).__name__}")
    p = cam.params
    w, h = _size_of(cam)
    return KannalaBrandt(
        fx=p[..., 0],
        fy=p[..., 1],
        cx=p[..., 2],
        cy=p[..., 3],
        k=p[..., 4:8],
        skew=torch.zeros_like(p[..., 0]),
        width=w,
        height=h,
        theta_limit=theta_limit,
    )


def pinhole_to_kornia(camera: Pinhole) -> Any:
    """``Pinhole`` -> ``kornia.sensors.camera.PinholeModel``."""
    from kornia.sensors.camera import PinholeModel

    _check_batch(camera)
    return PinholeModel(
        _image_size(camera), torch.stack([camera.fx, camera.fy, camera.cx, camera.cy], -1)
    )


def pinhole_from_kornia(camera: Any) -> Pinhole:
    """kornia ``PinholeModel`` (sensors.camera) or ``PinholeCamera`` (geometry) -> ``Pinhole``."""
    from kornia.geometry.camera import PinholeCamera
    from kornia.sensors.camera import PinholeModel

    cam = _unwrap(camera)
    if isinstance(cam, PinholeModel):
        p = cam.params
        w, h = _size_of(cam)
        return Pinhole(fx=p[..., 0], fy=p[..., 1], cx=p[..., 2], cy=p[..., 3], width=w, height=h)
    if isinstance(cam, PinholeCamera):
        K = cam.intrinsics
        if bool((K[..., 0, 1] != 0).any()):
            raise ValueError(
                "from_kornia: PinholeCamera has skew, which egogeom's Pinhole does not model"
            )
        w, h = _size_of(cam)
        return Pinhole(
            fx=K[..., 0, 0], fy=K[..., 1, 1], cx=K[..., 0, 2], cy=K[..., 1, 2], width=w, height=h
        )
    raise TypeError(
        f"from_kornia: expected kornia PinholeModel or PinholeCamera, got {type(cam).__name__}"
    )


def to_kornia(camera: CameraModel) -> Any:
    """Any egogeom camera kornia has a class for -> that kornia camera."""
    if isinstance(camera, KannalaBrandt):
        return kb_to_kornia(camera)
    if isinstance(camera, Pinhole):
        return pinhole_to_kornia(camera)
    raise TypeError(f"to_kornia: kornia has no class for {type(camera).__name__}")


def from_kornia(camera: Any) -> CameraModel:
    """A kornia camera (KannalaBrandtK3, PinholeModel, PinholeCamera) -> the egogeom camera."""
    from kornia.sensors.camera import KannalaBrandtK3

    if isinstance(_unwrap(camera), KannalaBrandtK3):
        return kb_from_kornia(camera)
    return pinhole_from_kornia(camera)
