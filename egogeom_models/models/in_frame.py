"""Models that predict in a rig frame X (L, M or F) and answer in the left camera L.

The refiner, the stereo fusion head, the EgoPoseFormer-style refiner and the mean pose share one
contract: ``forward`` returns ``joints_frame (B, J, 3)`` in X and ``T_frame_L (B, 4, 4)``
(:func:`egogeom.frames.T_frame_left` of the **tracked** device pose); the loss compares, in X,
with the ground-truth left-camera joints mapped by the same transform; the prediction in L is
``inv(T_frame_L) @ joints_frame``. Ground-truth poses are never read.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor

from egogeom import se3
from egogeom._checks import check_trailing
from egogeom_models.base import PoseModel, joints_loss, last_frame, target_left_cam

__all__ = ["InFrameModel", "tracked_rig", "target_in_frame"]


def tracked_rig(batch: Mapping[str, Any], dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """``(T_world_middle (B, 4, 4), T_middle_cam (B, V, 4, 4))`` of the window's last frame.

    ``T_world_middle_tracked (B, T, 4, 4)`` is the on-device pose of M; ``T_middle_cam`` the rig.
    """
    T_wm = last_frame(batch["T_world_middle_tracked"], "T_world_middle_tracked").to(dtype)
    T_mc = batch["T_middle_cam"]
    check_trailing("T_world_middle_tracked", T_wm, (4, 4))
    check_trailing("T_middle_cam", T_mc, (None, 4, 4))
    return T_wm, T_mc.to(dtype)


def target_in_frame(batch: Mapping[str, Any], T_frame_L: Tensor) -> Tensor:
    """``(B, J, 3)`` ground-truth left-camera joints of the last frame, mapped into X."""
    return se3.transform_points(T_frame_L, target_left_cam(batch).to(T_frame_L.dtype))


class InFrameModel(PoseModel):
    """Base of the models that predict ``joints_frame`` in a frame X given by ``T_frame_L``.

    Subclasses implement ``forward`` (returning at least ``joints_frame`` and ``T_frame_L``) and
    have ``config.loss`` (``"mse"`` or ``"l2"``).
    """

    config: Any

    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        y = out["joints_frame"]
        return joints_loss(
            y, target_in_frame(batch, out["T_frame_L"]).to(y.dtype), self.config.loss
        )

    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        return se3.transform_points(se3.inverse(out["T_frame_L"]), out["joints_frame"])
