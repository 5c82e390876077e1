"""Heatmaps and depth maps to 3D joints: the stereo backbone's two decoding conventions.

The backbone's head gives, per view and joint, a heatmap ``H`` and a depth map ``D`` on an
``h x w`` grid. Two conventions turn them into joints in each camera's frame:

* ``"egogeom"`` (:func:`egogeom.keypoints.unproject_25d`): ``P = softmax(beta H)`` with one
  positive temperature per joint (``exp`` of a learnable log, shared by the views), the expected
  cell mapped to pixels with the cell-centre convention, ``depth = sum(D P)``, and the camera's
  exact inverse (range or z depth).
* ``"framevision"``, the FRAME reference implementation's (to run its weights as trained):
  ``P = softmax(beta H)`` with one *raw* temperature per view and joint (initialised to 10), the
  expected column and row read as ``column / (w - 1)`` and ``row / (h - 1)`` of a 1 x 1 image
  (so cell 0 is pixel 0 and cell ``w - 1`` is pixel ``W``), ``depth = mean(D H)`` over the cells
  (the *raw* heatmap, not the distribution), a z-depth in the reference.

Either convention unprojects through the egogeom camera (``unprojection="exact"``) or through the
reference's five fixed-point steps (``"fixed_point"``,
:meth:`egogeom.cameras.KannalaBrandt.unproject_fixed_point`; Kannala-Brandt cameras only).
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor, nn

from egogeom.cameras.base import CameraModel
from egogeom.cameras.kannala_brandt import KannalaBrandt
from egogeom.keypoints import (
    Keypoints25D,
    cells_to_pixels,
    integrate_depth,
    soft_argmax,
    unproject_25d,
)

__all__ = ["Decoder", "Unprojection", "ViewJointTemperatures", "decode_maps"]

Decoder = Literal["egogeom", "framevision"]
Unprojection = Literal["exact", "fixed_point"]

#: The reference's fixed-point steps on theta.
FIXED_POINT_STEPS = 5


class ViewJointTemperatures(nn.Module):
    """One raw, learnable soft-argmax temperature per view and joint: ``beta (V, J)``.

    The ``"framevision"`` decoder's temperatures (the reference initialises them to 10 and lets
    them take any sign; a negative one makes the soft-argmax seek the map's minimum).
    """

    def __init__(self, views: int, num_joints: int, init_beta: float = 10.0) -> None:
        super().__init__()
        for name, v in (("views", views), ("num_joints", num_joints)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")
        self.beta = nn.Parameter(torch.full((views, num_joints), float(init_beta)))


def decode_maps(
    cameras: CameraModel,
    heatmaps: Tensor,
    depthmaps: Tensor,
    beta: Tensor,
    *,
    decoder: Decoder = "egogeom",
    depth_kind: Literal["range", "z"] = "range",
    unprojection: Unprojection = "exact",
) -> Keypoints25D:
    """``heatmaps``/``depthmaps (..., V, J, h, w)`` -> joints in each view's camera frame.

    Args:
        cameras: batch shape broadcasting against the maps' ``(..., V)``, at the image size.
        heatmaps, depthmaps: raw head outputs.
        beta: temperatures broadcasting against ``(..., V, J)``: ``(J,)`` or ``(V, J)``.
        decoder: ``"egogeom"`` or ``"framevision"`` (module docstring).
        depth_kind: ``"range"`` or ``"z"`` (``"fixed_point"`` needs ``"z"``).
        unprojection: ``"exact"`` or ``"fixed_point"``.

    Returns:
        :class:`~egogeom.keypoints.Keypoints25D` with ``points (..., V, J, 3)``.
    """
    if decoder not in ("egogeom", "framevision"):
        raise ValueError(f"decoder: expected 'egogeom' or 'framevision', got {decoder!r}")
    if unprojection not in ("exact", "fixed_point"):
        raise ValueError(f"unprojection: expected 'exact' or 'fixed_point', got {unprojection!r}")
    if unprojection == "fixed_point" and depth_kind != "z":
        raise ValueError(
            f"depth_kind: the fixed-point unprojection reads z depths, got {depth_kind!r}"
        )
    if decoder == "egogeom" and unprojection == "exact":
        return unproject_25d(cameras, heatmaps, depthmaps, beta, depth_kind=depth_kind)
    coords, probs = soft_argmax(heatmaps, beta)
    h, w = heatmaps.shape[-2:]
    if decoder == "egogeom":
        uv = cells_to_pixels(coords, (w, h), (cameras.width, cameras.height))
        depth = integrate_depth(depthmaps, probs)
    else:
        if h < 2 or w < 2:
            raise ValueError(
                f"heatmaps: the framevision decoder needs maps of at least 2 x 2 cells, got "
                f"{h} x {w}"
            )
        scale = coords.new_tensor([cameras.width / (w - 1), cameras.height / (h - 1)])
        uv = coords * scale
        depth = (depthmaps * heatmaps).mean((-2, -1))
    if unprojection == "exact":
        points, valid = cameras.unproject_depth(uv, depth, kind=depth_kind)
    else:
        if not isinstance(cameras, KannalaBrandt):
            raise TypeError(
                "unprojection='fixed_point' is the Kannala-Brandt reference inverse; got a "
                f"{type(cameras).__name__} camera"
            )
        points, valid = cameras.unproject_fixed_point(uv, depth, FIXED_POINT_STEPS)
    batch = points.shape[:-1]
    valid = (valid & (depth > 0)).expand(batch)
    return Keypoints25D(points, uv.expand(*batch, 2), depth.expand(batch), valid, probs)
