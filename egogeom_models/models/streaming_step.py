"""The streaming form of the image models: one stereo frame + tracked device pose in, one pose out.

A step is a module ``step(images (B, 2, 3, H, W), T_world_device (B, 4, 4)) -> (B, J, 3)``
(the frame's joints in the left camera L) with the rig (cameras and extrinsics) fixed at
construction, and a ``reset()`` that starts a new stream:

* a model with a history (FRAME) offers its own: ``model.streaming(cameras, T_device_cams,
  batch_size)`` (:class:`~egogeom_models.models.frame_model.streaming.StreamingFRAME`, a ring
  buffer of its backbone's predictions);
* every other image model (EgoWholeBody, the FRAME backbone, EgoGlass, UnrealEgo,
  EgoPoseFormer) reads only the window's last frame: :class:`FrameStep` builds that one-frame
  batch from the step's inputs and fixed rig buffers and calls the model's own ``forward`` and
  ``predict_camera``. The step therefore runs exactly the code of the batched model (heads,
  branches, camera checks): there is no second forward pass to keep in line with it.

:func:`streaming_step` picks the form. The models on cached predictions (refiner, fusion, STF)
read no images and have no step of their own; the STF streams inside FRAME.
"""

from __future__ import annotations

from typing import Any

from torch import Tensor, nn

from egogeom import se3
from egogeom.cameras.base import CameraModel
from egogeom_models.base import PoseModel

__all__ = ["FrameStep", "check_stream_rig", "streaming_step"]


def check_stream_rig(cameras: Any, T_device_cams: Tensor, batch_size: int) -> Tensor:
    """Validates a step's rig: ``cameras`` of batch shape ``(2,)`` (left, right),
    ``T_device_cams (2, 4, 4)`` rigid (``T_middle_cam``), ``batch_size`` a positive integer.
    Returns ``T_device_cams`` as checked by :func:`egogeom.se3.check_rigid`."""
    if not isinstance(cameras, CameraModel) or tuple(cameras.batch_shape) != (2,):
        raise ValueError(
            "cameras: expected a CameraModel of batch shape (2,) (left, right), got "
            f"{getattr(cameras, 'batch_shape', type(cameras).__name__)}"
        )
    T_device_cams = se3.check_rigid("T_device_cams", T_device_cams)
    if T_device_cams.shape != (2, 4, 4):
        raise ValueError(
            f"T_device_cams: expected shape (2, 4, 4), got {tuple(T_device_cams.shape)}"
        )
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size: expected a positive integer, got {batch_size!r}")
    return T_device_cams


class FrameStep(nn.Module):
    """A per-frame image model as a streaming step (module docstring).

    Args:
        model: a :class:`~egogeom_models.base.PoseModel` that reads ``images`` (and any of
            ``cameras``, ``T_world_middle_tracked``, ``T_middle_cam``).
        cameras: the rig's two cameras, batch shape ``(2,)`` (left, right), at the image size.
        T_device_cams: ``(2, 4, 4)`` ``T_middle_cam`` (the device frame is M).
        batch_size: B, streams processed side by side.

    ``forward(images, T_world_device)``: ``images (B, 2, 3, H, W)`` uint8 (or [0, 1] float, as
    in a batch), ``T_world_device (B, 4, 4)`` the tracked pose of M -> ``(B, J, 3)`` in L, the
    model's ``predict_camera`` on the one-frame window. Gradients follow the caller's mode.
    """

    T_middle_cam: Tensor  # buffer (registered in __init__)

    def __init__(
        self, model: PoseModel, cameras: CameraModel, T_device_cams: Tensor, batch_size: int = 1
    ) -> None:
        super().__init__()
        if not isinstance(model, PoseModel) or "images" not in model.inputs:
            raise ValueError(
                f"model: expected a PoseModel that reads images, got {type(model).__name__} "
                f"(inputs {sorted(getattr(model, 'inputs', ()))})"
            )
        T_device_cams = check_stream_rig(cameras, T_device_cams, batch_size)
        self.model = model
        dtype = next(model.parameters()).dtype
        # Plain attribute (a tensor container, not a Module); _apply moves/casts it with us.
        self.cameras = type(cameras).stack([cameras.to(dtype)] * batch_size, 0)  # (B, 2)
        T = T_device_cams.to(dtype)
        self.register_buffer("T_middle_cam", T.expand(batch_size, 2, 4, 4).clone())

    def _apply(self, fn: Any, recurse: bool = True) -> FrameStep:
        super()._apply(fn, recurse)
        self.cameras = self.cameras.map_tensors(fn)
        return self

    def reset(self) -> None:
        """Nothing to forget (the step keeps no state); the interface of every step."""

    def forward(self, images: Tensor, T_world_device: Tensor) -> Tensor:
        batch = {
            "images": images[:, None],  # (B, T=1, 2, 3, H, W)
            "cameras": self.cameras,
            "T_world_middle_tracked": T_world_device[:, None],
            "T_middle_cam": self.T_middle_cam,
        }
        return self.model.predict_camera(batch, self.model(batch))


def streaming_step(
    model: PoseModel, cameras: CameraModel, T_device_cams: Tensor, batch_size: int = 1
) -> nn.Module:
    """The streaming form of ``model``: its own ``model.streaming(...)`` when it keeps a history
    (FRAME), else a :class:`FrameStep`. Raises ``ValueError`` for a model that reads no images."""
    own = getattr(model, "streaming", None)
    if callable(own):
        step = own(cameras, T_device_cams, batch_size)
        assert isinstance(step, nn.Module)
        return step
    return FrameStep(model, cameras, T_device_cams, batch_size)
