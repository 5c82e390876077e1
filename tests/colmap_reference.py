"""The comparison with pycolmap that the COLMAP-model tests share."""

from __future__ import annotations

import numpy as np
import torch

from egogeom.cameras import CameraModel


def assert_matches_pycolmap(
    ours: CameraModel, ref, points: np.ndarray, atol_uv: float, atol_xy: float
) -> None:
    """``ours`` projects ``points`` (N, 3) to pycolmap's pixels (COLMAP's corner convention
    shifted by half a pixel) and unprojects those pixels to COLMAP's normalized image
    coordinates (our rays divided by z), all valid."""
    uv_ref = np.asarray(ref.img_from_cam(points)) - 0.5  # COLMAP corner -> pixel centres
    uv, valid = ours.project(torch.from_numpy(points))
    assert bool(valid.all())
    np.testing.assert_allclose(uv.numpy(), uv_ref, atol=atol_uv, rtol=0)
    rays, ok = ours.unproject(torch.from_numpy(uv_ref))
    xy_ref = np.asarray(ref.cam_from_img(uv_ref + 0.5))
    assert bool(ok.all())
    np.testing.assert_allclose((rays[:, :2] / rays[:, 2:]).numpy(), xy_ref, atol=atol_xy, rtol=0)
