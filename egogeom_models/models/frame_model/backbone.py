"""FRAME stereo backbone (paper Sec. 4.1): two fisheye images -> J_L, J_R in their camera frames.

Pipeline, per stereo frame (the window's last frame of a batch):

1. one :class:`~egogeom_models.nn.ResNetTrunk` (stride 16) shared by both views:
   ``(B, V=2, 3, H, W) -> (B, V, C, h, w)`` in a single pass over ``B * V`` images;
2. the head:

   * shared head (SH, the paper's): the features of both views concatenated on channels,
     ``(B, 2C, h, w)``, and one :class:`~egogeom_models.nn.HeatmapDepthHead` with ``views=2``
     predicts, for each view and joint, a heatmap and a depth map (Conv3x3 -> ReLU -> Conv3x3);
   * independent heads (``shared_head=False``, the ablation's "w/o SH"): one head per view that
     sees only its own view's features;

3. 2.5D -> 3D with :func:`egogeom.keypoints.unproject_25d` through each view's own egogeom camera
   (``cameras`` of batch shape (B, V) broadcast against the maps' (B, V)); the soft-argmax
   temperature is learnable per joint (LSA, :class:`egogeom.keypoints.LearnableSoftArgmax`) or
   the fixed ``init_beta`` (``lsa=False``).

Loss: L2 in camera coordinates on both views' predictions against ``joints_cam`` (the paper's
"L2 loss on both predictions of the model in camera coordinates").

:func:`stereo_joints` is the tensor-level core (images + cameras -> joints), used by the batched
model and by :class:`egogeom_models.models.frame_model.streaming.StreamingFRAME`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar, Literal

import torch
from torch import Tensor, nn

from egogeom.keypoints import Keypoints25D, LearnableSoftArgmax
from egogeom_models.base import LEFT, PoseModel, joints_loss, normalize_images
from egogeom_models.fields import added
from egogeom_models.models.frame_model.decoder import (
    Decoder,
    Unprojection,
    ViewJointTemperatures,
    decode_maps,
)
from egogeom_models.nn.heads import HeatmapDepthHead
from egogeom_models.nn.precision import full_precision
from egogeom_models.nn.trunk import ResNetTrunk, TrunkConfig
from egogeom_models.registry import register

__all__ = ["FrameBackboneConfig", "FrameBackbone"]

VIEWS = 2


@dataclasses.dataclass(frozen=True)
class FrameBackboneConfig:
    """Stereo backbone settings.

    Attributes:
        num_joints: J.
        trunk: the ResNet trunk shared by both views (ResNet-50 at width 64 in the paper).
        head_hidden: middle channels of the conv head.
        head_upsample: x2 upsampling stages of the head (maps at stride ``16 / 2**n``).
        shared_head: one head over the concatenated stereo features (SH) or one head per view.
        lsa: learnable per-joint soft-argmax temperature (LSA) or the fixed ``init_beta``.
        init_beta: (initial) soft-argmax temperature.
        depth_init: initial depth of the depth maps (metres).
        depth_kind: ``"range"`` (along the ray, valid past 90 degrees) or ``"z"``.
        loss: ``"mse"`` (squared coordinate error) or ``"l2"`` (mean distance, the reference
            implementation's loss).
        decoder: how maps become joints (:mod:`~egogeom_models.models.frame_model.decoder`):
            ``"egogeom"`` (one positive temperature per joint, cell centres, expected depth) or
            ``"framevision"`` (the reference's: a raw temperature per view and joint,
            ``column / (w - 1)``, the mean of depth map x raw heatmap as a z-depth).
        unprojection: ``"exact"`` (the egogeom camera's inverse) or ``"fixed_point"`` (the
            reference's five fixed-point steps, Kannala-Brandt cameras, valid below 90 degrees).
    """

    num_joints: int = 15
    trunk: TrunkConfig = dataclasses.field(default_factory=TrunkConfig)
    head_hidden: int = 256
    head_upsample: int = 0
    shared_head: bool = True
    lsa: bool = True
    init_beta: float = 1.0
    depth_init: float = 1.0
    depth_kind: Literal["range", "z"] = "range"
    loss: Literal["mse", "l2"] = "mse"
    decoder: Decoder = added("egogeom")
    unprojection: Unprojection = added("exact")


@register(FrameBackboneConfig, "frame_backbone")
class FrameBackbone(PoseModel):
    """See the module docstring.

    ``forward`` returns ``joints_cam (B, V, J, 3)`` (view v in camera v's frame), ``uv (B, V, J,
    2)``, ``depth``/``valid (B, V, J)``, ``heatmaps``/``depthmaps (B, V, J, h, w)``.
    ``predict_camera`` returns the left view's joints ``(B, J, 3)``.
    """

    inputs: ClassVar[frozenset[str]] = frozenset({"images", "cameras"})
    amp_safe: ClassVar[bool] = True  # geometry in full precision (nn.precision)

    def __init__(self, config: FrameBackboneConfig | None = None) -> None:
        super().__init__()
        cfg = config or FrameBackboneConfig()
        if cfg.depth_kind not in ("range", "z"):
            raise ValueError(f"depth_kind: expected 'range' or 'z', got {cfg.depth_kind!r}")
        if not cfg.init_beta > 0:
            raise ValueError(f"init_beta: expected a positive temperature, got {cfg.init_beta!r}")
        if cfg.decoder not in ("egogeom", "framevision"):
            raise ValueError(f"decoder: expected 'egogeom' or 'framevision', got {cfg.decoder!r}")
        if cfg.unprojection not in ("exact", "fixed_point"):
            raise ValueError(
                f"unprojection: expected 'exact' or 'fixed_point', got {cfg.unprojection!r}"
            )
        if cfg.unprojection == "fixed_point" and cfg.depth_kind != "z":
            raise ValueError(
                f"depth_kind: unprojection='fixed_point' reads z depths; set depth_kind='z' "
                f"(got {cfg.depth_kind!r})"
            )
        self.config = cfg
        J = cfg.num_joints
        self.trunk = ResNetTrunk(cfg.trunk)
        C = self.trunk.out_channels
        if cfg.shared_head:
            self.head = HeatmapDepthHead(
                VIEWS * C, J, cfg.head_hidden, VIEWS, cfg.depth_init, cfg.head_upsample
            )
        else:
            self.heads = nn.ModuleList(
                HeatmapDepthHead(C, J, cfg.head_hidden, 1, cfg.depth_init, cfg.head_upsample)
                for _ in range(VIEWS)
            )
        if cfg.decoder == "framevision":
            # Its depth is the mean of depth map x raw heatmap: from the head's near-zero
            # last layer both factors, and so both gradients, would start at ~0. The
            # reference starts from PyTorch's default initialisation of that layer.
            for head in self._heads():
                last = head.net[-1]
                assert isinstance(last, nn.Conv2d)
                last.reset_parameters()
        # LSA off keeps the module (same state-dict layout) but freezes the temperature.
        self.soft_argmax: LearnableSoftArgmax | ViewJointTemperatures
        if cfg.decoder == "egogeom":
            self.soft_argmax = LearnableSoftArgmax(J, cfg.init_beta)
        else:
            self.soft_argmax = ViewJointTemperatures(VIEWS, J, cfg.init_beta)
        for p in self.soft_argmax.parameters():
            p.requires_grad_(cfg.lsa)

    def _heads(self) -> list[HeatmapDepthHead]:
        return [self.head] if self.config.shared_head else list(self.heads)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ tensor-level core
    def maps(self, images: Tensor) -> tuple[Tensor, Tensor]:
        """``images: (B, V, 3, H, W)`` normalized float -> heatmaps, depth maps ``(B, V, J, h, w)``.

        No data-dependent control flow (traceable by ``torch.compile``/``torch.export``).
        """
        if images.ndim != 5 or images.shape[1] != VIEWS or images.shape[2] != 3:
            raise ValueError(
                f"images: expected shape (B, {VIEWS}, 3, H, W), got {tuple(images.shape)}"
            )
        B, V = images.shape[:2]
        H, W = images.shape[-2:]
        s = ResNetTrunk.stride
        if H % s or W % s:
            raise ValueError(f"images: height and width must be multiples of {s}, got {H}x{W}")
        feats = self.trunk(images.flatten(0, 1))  # (B*V, C, h, w): one trunk, both views
        feats = feats.unflatten(0, (B, V))
        if self.config.shared_head:
            out = self.head(feats.flatten(1, 2))  # concatenated stereo features (B, V*C, h, w)
            return out.heatmaps, out.depthmaps
        outs = [head(feats[:, v]) for v, head in enumerate(self.heads)]
        heat = torch.cat([o.heatmaps for o in outs], 1)
        depth = torch.cat([o.depthmaps for o in outs], 1)
        return heat, depth

    def keypoints(self, images: Tensor, cameras: Any) -> tuple[Keypoints25D, Tensor, Tensor]:
        """``images (B, V, 3, H, W)`` normalized, ``cameras`` of batch shape (B, V) or (V,) ->
        (:class:`~egogeom.keypoints.Keypoints25D` with ``points (B, V, J, 3)``, heatmaps,
        depth maps); the maps and the geometry in the parameters' dtype under autocast too."""
        dtype = self.soft_argmax.beta.dtype
        heat, depth = self.maps(images)
        return self.decode(heat, depth, cameras), heat.to(dtype), depth.to(dtype)

    def decode(self, heatmaps: Tensor, depthmaps: Tensor, cameras: Any) -> Keypoints25D:
        """Maps ``(..., V, J, h, w)`` -> :class:`~egogeom.keypoints.Keypoints25D` of ``points
        (..., V, J, 3)`` with this backbone's decoder, temperatures and unprojection; cameras
        broadcast against ``(..., V)``. The maps are cast to the parameters' dtype and the
        geometry runs outside autocast."""
        cfg = self.config
        dtype = self.soft_argmax.beta.dtype
        heatmaps, depthmaps = heatmaps.to(dtype), depthmaps.to(dtype)
        with full_precision(heatmaps.device):
            return decode_maps(
                cameras,
                heatmaps,
                depthmaps,
                self.soft_argmax.beta,
                decoder=cfg.decoder,
                depth_kind=cfg.depth_kind,
                unprojection=cfg.unprojection,
            )

    # ------------------------------------------------------------------ PoseModel
    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        self.check_batch(batch)
        dtype = next(self.parameters()).dtype
        imgs = batch["images"]
        if imgs.ndim != 6 or imgs.shape[2] != VIEWS:
            raise ValueError(
                f"images: expected shape (B, T, {VIEWS}, 3, H, W) (left, right), "
                f"got {tuple(imgs.shape)}"
            )
        images = normalize_images(imgs[:, -1], dtype)  # (B, V, 3, H, W), last frame
        cams = batch["cameras"]
        if tuple(cams.batch_shape)[-1:] != (VIEWS,):
            raise ValueError(
                f"cameras: expected batch shape (B, {VIEWS}), got {tuple(cams.batch_shape)}"
            )
        cams = cams.to(dtype)
        if (cams.width, cams.height) != (images.shape[-1], images.shape[-2]):
            raise ValueError(
                f"cameras: {cams.width}x{cams.height} but images are "
                f"{images.shape[-1]}x{images.shape[-2]} (FrameDataset(image_size=...) resizes both)"
            )
        kp, heat, depth = self.keypoints(images, cams)
        return {
            "joints_cam": kp.points,
            "uv": kp.uv,
            "depth": kp.depth,
            "valid": kp.valid,
            "heatmaps": heat,
            "depthmaps": depth,
        }

    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        gt = batch["joints_cam"]
        if gt.ndim != 5 or gt.shape[2] != VIEWS:
            raise ValueError(f"joints_cam: expected shape (B, T, 2, J, 3), got {tuple(gt.shape)}")
        return joints_loss(out["joints_cam"], gt[:, -1], self.config.loss)

    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        return out["joints_cam"][:, LEFT]

    def predict_views(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        """``(B, V, J, 3)`` both views' joints, each in its camera frame (what a stereo cache
        stores for ``fusion``/``stf``)."""
        return out["joints_cam"]
