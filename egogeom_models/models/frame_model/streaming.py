"""FRAME end to end: the batched two-stage model (``frame``) and its streaming form.

* :class:`FRAME` (registry name ``frame``): :class:`~egogeom_models.models.frame_model.backbone.
  FrameBackbone` on every frame of a window ``images (B, T, 2, 3, H, W)`` (the window already at
  15 Hz: ``DataConfig(window=20, undersample=2)``) -> ``J_L, J_R`` per step ->
  the :class:`~egogeom_models.models.frame_model.stf.STF` in the latest F -> last step in the left
camera. The
  paper trains the stages separately (backbone first, then STF on cross-training-cached
  predictions); :class:`FRAME` assembles trained stages for evaluation and latency measurements
  (its loss, the sum of both stages' losses, serves smoke runs and optional fine-tuning).
* :class:`StreamingFRAME`: one stereo frame and one tracked device pose in, one 3D pose out.
  A ring buffer of the last ``window`` backbone predictions and device poses lives in tensors
  (registered buffers, shifted by one slot per step); the first step after :meth:`reset`
  fills every slot with the first frame, so the warm-up pads by repeating the oldest step (and
  ``padding="mask"`` hides the slots not yet filled), exactly as the batched STF pads a short
  window. ``forward`` has no data-dependent Python control flow or host syncs: it compiles with
  ``torch.compile(fullgraph=True)`` and exports with ``torch.export.export``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from egogeom import se3
from egogeom.cameras.base import CameraModel
from egogeom_models.base import LEFT, PoseModel, joints_loss, normalize_images
from egogeom_models.models.frame_model.backbone import FrameBackbone, FrameBackboneConfig
from egogeom_models.models.frame_model.stf import STF, STFConfig, align_history
from egogeom_models.models.streaming_step import check_stream_rig
from egogeom_models.registry import register

__all__ = ["FRAMEConfig", "FRAME", "StreamingFRAME"]


@dataclasses.dataclass(frozen=True)
class FRAMEConfig:
    """FRAME = stereo backbone + STF.

    Attributes:
        backbone: :class:`FrameBackboneConfig`; stf: :class:`STFConfig` (same ``num_joints``).
        backbone_weight: weight of the backbone's camera-frame loss in :meth:`FRAME.loss`.
    """

    backbone: FrameBackboneConfig = dataclasses.field(default_factory=FrameBackboneConfig)
    stf: STFConfig = dataclasses.field(default_factory=STFConfig)
    backbone_weight: float = 1.0


@register(FRAMEConfig, "frame")
class FRAME(PoseModel):
    """See the module docstring. ``forward`` returns the STF outputs plus ``joints_cam (B, T, V,
    J, 3)`` (the backbone's per-step predictions)."""

    inputs: ClassVar[frozenset[str]] = frozenset(
        {"images", "cameras", "T_world_middle_tracked", "T_middle_cam"}
    )
    targets: ClassVar[frozenset[str]] = frozenset({"joints_cam", "joints_world"})
    amp_safe: ClassVar[bool] = True  # geometry in full precision (nn.precision)

    def __init__(self, config: FRAMEConfig | None = None) -> None:
        super().__init__()
        cfg = config or FRAMEConfig()
        if cfg.backbone.num_joints != cfg.stf.num_joints or cfg.stf.views != 2:
            raise ValueError(
                f"FRAMEConfig: backbone and stf must agree on J (got {cfg.backbone.num_joints} "
                f"and {cfg.stf.num_joints}) and the STF must take 2 views (got {cfg.stf.views})"
            )
        self.config = cfg
        self.backbone = FrameBackbone(cfg.backbone)
        self.stf = STF(cfg.stf)

    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        self.check_batch(batch)
        dtype = next(self.parameters()).dtype
        imgs = batch["images"]
        if imgs.ndim != 6 or imgs.shape[2] != 2:
            raise ValueError(f"images: expected shape (B, T, 2, 3, H, W), got {tuple(imgs.shape)}")
        # The STF sees at most its window: older frames would not change the output.
        W = self.config.stf.window
        if imgs.shape[1] > W:
            batch = {
                **batch,
                "images": imgs[:, -W:],
                "T_world_middle_tracked": batch["T_world_middle_tracked"][:, -W:],
            }
            imgs = batch["images"]
        B, T = imgs.shape[:2]
        heat, depth = self.backbone.maps(normalize_images(imgs.flatten(0, 1), dtype))
        heat, depth = heat.unflatten(0, (B, T)).to(dtype), depth.unflatten(0, (B, T)).to(dtype)
        cams = batch["cameras"].to(dtype).unsqueeze(1)  # (B, 1, V) against maps (B, T, V)
        kp = self.backbone.decode(heat, depth, cams)  # the geometry outside autocast
        out = self.stf({**batch, "initial_views": kp.points})
        out["joints_cam"] = kp.points
        return out

    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        loss, parts = self.stf.loss(batch, out)
        n = out["joints_cam"].shape[1]
        gt = batch["joints_cam"][:, -n:].to(out["joints_cam"].dtype)
        bb, bb_parts = joints_loss(out["joints_cam"], gt, self.backbone.config.loss)
        total = loss + self.config.backbone_weight * bb
        return total, {
            "loss": float(total.detach()),
            "stf_loss": parts["loss"],
            "mpjpe_mm": parts["mpjpe_mm"],
            "backbone_mpjpe_mm": bb_parts["mpjpe_mm"],
        }

    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        return self.stf.predict_camera(batch, out)

    def streaming(
        self, cameras: CameraModel, T_device_cams: Tensor, batch_size: int = 1
    ) -> StreamingFRAME:
        """A :class:`StreamingFRAME` sharing this model's backbone and STF."""
        return StreamingFRAME(self.backbone, self.stf, cameras, T_device_cams, batch_size)


class StreamingFRAME(nn.Module):
    """One stereo frame + tracked device pose in, the left-camera 3D pose out (see module doc).

    Args:
        backbone: a :class:`FrameBackbone`; stf: an :class:`STF` (same J, V = 2).
        cameras: the rig's two cameras, batch shape ``(2,)`` (left, right), at the image size.
        T_device_cams: ``(2, 4, 4)`` ``T_middle_cam`` (the device frame is M).
        batch_size: B, streams processed side by side (1 on a headset).

    Call it at the STF's rate (15 Hz in the paper: every second frame of a 30 fps stream).
    """

    # buffers (registered in __init__)
    T_device_cams: Tensor
    preds: Tensor
    poses: Tensor
    count: Tensor

    def __init__(
        self,
        backbone: FrameBackbone,
        stf: STF,
        cameras: CameraModel,
        T_device_cams: Tensor,
        batch_size: int = 1,
    ) -> None:
        super().__init__()
        T_device_cams = check_stream_rig(cameras, T_device_cams, batch_size)
        cfg = stf.config
        if backbone.config.num_joints != cfg.num_joints or cfg.views != 2:
            raise ValueError("backbone and stf must agree on J, and the STF must take 2 views")
        self.backbone, self.stf = backbone, stf
        dtype = stf.embed.weight.dtype
        # Plain attribute (a tensor container, not a Module); _apply moves/casts it with us.
        self.cameras = cameras.to(dtype)
        W, T, J = cfg.window, batch_size, cfg.num_joints
        self.register_buffer("T_device_cams", T_device_cams.to(dtype))
        self.register_buffer("preds", torch.zeros(T, W, 2, J, 3, dtype=dtype))
        self.register_buffer("poses", torch.eye(4, dtype=dtype).expand(T, W, 4, 4).clone())
        self.register_buffer("count", torch.zeros((), dtype=torch.long))

    def _apply(self, fn: Any, recurse: bool = True) -> StreamingFRAME:
        super()._apply(fn, recurse)
        self.cameras = self.cameras.map_tensors(fn)
        return self

    @torch.no_grad()
    def reset(self) -> None:
        """Forget the history (the next step starts a new warm-up)."""
        self.count.zero_()

    def forward(self, images: Tensor, T_world_device: Tensor) -> Tensor:
        """One step.

        Args:
            images: ``(B, 2, 3, H, W)`` the stereo frame, uint8 or ImageNet-normalized float.
            T_world_device: ``(B, 4, 4)`` the tracked device (M) pose of this frame.

        Returns:
            ``(B, J, 3)`` the fused joints of this frame in the left camera frame.
        """
        dtype = self.preds.dtype
        x = normalize_images(images, dtype) if images.dtype == torch.uint8 else images.to(dtype)
        new = self.backbone.keypoints(x, self.cameras)[0].points  # (B, 2, J, 3)
        pose = T_world_device.to(dtype)
        first = self.count == 0  # 0-dim tensor: a select, not a Python branch
        preds = torch.where(
            first,
            new[:, None].expand_as(self.preds),
            torch.cat([self.preds[:, 1:], new[:, None]], 1),
        )
        poses = torch.where(
            first,
            pose[:, None].expand_as(self.poses),
            torch.cat([self.poses[:, 1:], pose[:, None]], 1),
        )
        with torch.no_grad():
            self.preds.copy_(preds)
            self.poses.copy_(poses)
            self.count.add_(1)
        W = self.stf.config.window
        filled = self.count.clamp(max=W)
        valid = torch.arange(W, device=preds.device) >= W - filled
        cams = self.T_device_cams.expand(preds.shape[0], 2, 4, 4)
        c = self.stf.config
        al = align_history(preds, poses, cams, c.up, c.floor_height, c.floor_offset)
        y = self.stf.encode(al.points, valid)[:, -1]
        return se3.transform_points(se3.inverse(al.T_floor_cam[:, -1, LEFT]), y)
