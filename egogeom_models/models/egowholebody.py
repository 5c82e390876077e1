"""EgoWholeBody-style monocular model: left image -> pixel-aligned heatmaps + depths -> 3D in L.

Pipeline (paper Sec. 4.1, monocular): the left image of the window's last frame goes through a
front end that yields, per joint, a heatmap and a depth map on a grid of image positions, then the
2.5D step of :mod:`egogeom.keypoints` turns them into joints in the left camera frame L through
the batch's own left camera (range depth by default, valid past 90 degrees):

* ``front_end="resnet"``: :class:`~egogeom_models.nn.ResNetTrunk` (stride 16) ->
  :class:`~egogeom_models.nn.HeatmapDepthHead` -> :class:`egogeom.keypoints.Unproject25D`
  (learnable per-joint soft-argmax temperature);
* ``front_end="fisheye_vit"``: :class:`~egogeom_models.nn.FisheyeViT` tokens on tangent planes ->
  per-token heatmap and depth -> :class:`egogeom.keypoints.LearnableSoftArgmax` over the tokens,
  expected token-centre pixel and :func:`egogeom.keypoints.integrate_depth`, then
  ``camera.unproject_depth``.

:meth:`EgoWholeBody.keypoints` (images + left camera -> joints in L) is the tensor-level core
and :meth:`EgoWholeBody.maps` the one place that picks the ``resnet`` head: ``forward`` and the
streaming step (:class:`~egogeom_models.models.streaming_step.FrameStep`, which calls
``forward``) run the same code, skip head included.

Loss: L2 in camera coordinates against ``joints_cam`` of the left view (``loss="mse"``, the paper's
squared error, or ``"l2"`` the mean joint distance). ``uv_weight > 0`` adds a 2D term (beyond the
paper): the mean squared soft-argmax pixel error ``|(uv - uv_gt) / W|^2`` against the ground truth
projected by the batch's left camera (:func:`~egogeom_models.base.projected_joints`), over the
joints that project inside the image. It
supervises where each heatmap peaks directly, which a small network trained from scratch learns
much more slowly from the 3D error alone.

``head_skips=True`` (beyond the paper) uses :class:`~egogeom_models.nn.SkipHeatmapDepthHead`:
maps at stride 4 with skip connections from the trunk's stride-8 and stride-4 features
(``head_upsample`` is then unused). ``heatmap_ce_weight > 0`` adds the cross-entropy of each
soft-argmax distribution ``softmax(beta H_j)`` to a normalised Gaussian of ``ce_sigma`` cells at
the ground-truth pixel (:func:`~egogeom_models.models.heatmap2d.gaussian_heatmaps`), over the
joints that project inside the image: dense supervision of where the mass goes, which the
soft-argmax's mean alone leaves free.

``pose_branch=True`` (beyond the paper, ``resnet`` front end) adds a branch for the joints the
image cannot place: a soft-argmax can only put a joint on the image grid, but the neck and often
the shoulders lie past a 190 degree lens's image circle. An MLP on the trunk's pooled features
regresses every joint directly in L (``r_j``) and a per-joint gate ``g_j = sigmoid(.)`` from the
same features blends the two: ``X_j = g_j X_heatmap_j + (1 - g_j) r_j``. The gate starts at
sigmoid(3) = 0.953 on the heatmap and the branch at the origin, so training begins as without it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, ClassVar, Literal

import torch
from torch import Tensor, nn

from egogeom.keypoints import (
    Keypoints25D,
    LearnableSoftArgmax,
    Unproject25D,
    pixels_to_cells,
    soft_argmax,
    unproject_cells,
)
from egogeom_models.base import (
    LEFT,
    PoseModel,
    joints_loss,
    left_camera,
    left_images,
    projected_joints,
    target_left_cam,
)
from egogeom_models.nn.fisheye_vit import FisheyeViT, FisheyeViTConfig
from egogeom_models.nn.heads import HeatmapDepthHead, SkipHeatmapDepthHead
from egogeom_models.nn.precision import full_precision
from egogeom_models.nn.trunk import ResNetTrunk, TrunkConfig
from egogeom_models.registry import register

__all__ = ["EgoWholeBodyConfig", "EgoWholeBody", "heatmap_cross_entropy", "uv_error"]


def _inside(target: Tensor, image_size: tuple[int, int]) -> Tensor:
    """``(..., J)`` the projected joint is finite and inside the image rectangle."""
    W, H = image_size
    return (
        torch.isfinite(target).all(-1)
        & (target[..., 0] > -0.5)
        & (target[..., 0] < W - 0.5)
        & (target[..., 1] > -0.5)
        & (target[..., 1] < H - 0.5)
    )


def heatmap_cross_entropy(
    probs: Tensor, target: Tensor, image_size: tuple[int, int], sigma: float = 1.0
) -> Tensor:
    """Mean cross-entropy of ``probs`` to normalised Gaussians at the target pixels, over the
    joints that project inside the image (0 when there are none).

    The Gaussian target is separable, ``g(y, x) = g_y(y) g_x(x)``, and so is its normalisation
    over the grid, so ``-sum g log p = -sum_y g_y(y) sum_x g_x(x) log p(y, x)`` needs only the
    two 1D factors, never the ``(B, J, h, w)`` target maps.

    Args:
        probs: ``(B, J, h, w)`` soft-argmax distributions (sum 1 over the map).
        target: ``(B, J, 2)`` projected ground truth (pixels; NaN where it does not project).
        image_size: ``(W, H)`` of the image the maps cover; sigma: Gaussian std in cells.
    """
    inside = _inside(target, image_size)
    h, w = probs.shape[-2:]
    t = torch.where(inside[..., None], target.to(probs.dtype), 0.0)  # NaN never enters
    cells = pixels_to_cells(t, (w, h), image_size)  # (B, J, 2)

    def factor(n: int, centre: Tensor) -> Tensor:  # (B, J, n) normalised 1D Gaussian
        d2 = (torch.arange(n, dtype=probs.dtype, device=probs.device) - centre[..., None]).square()
        g = torch.exp(d2 * (-0.5 / (sigma * sigma)))
        return g / g.sum(-1, keepdim=True).clamp_min(1e-12)

    gx, gy = factor(w, cells[..., 0]), factor(h, cells[..., 1])
    log_p = probs.clamp_min(1e-12).log()
    ce = -((log_p * gx[..., None, :]).sum(-1) * gy).sum(-1)  # (B, J)
    return (ce * inside).sum() / inside.sum().clamp_min(1)


def uv_error(uv: Tensor, target: Tensor, image_size: tuple[int, int]) -> Tensor:
    """Mean squared pixel error in image-width units over the joints that project inside.

    Args:
        uv: ``(B, J, 2)`` predicted pixels.
        target: ``(B, J, 2)`` projected ground truth (pixels; outside the image or non-finite
            where the joint does not project).
        image_size: ``(W, H)``.

    Returns:
        scalar ``mean |(uv - target) / W|^2`` over the inside joints (0 when there are none).
    """
    W, _ = image_size
    t = target.to(uv.dtype)
    inside = _inside(t, image_size)
    t = torch.where(inside[..., None], t, uv.detach())  # no gradient from outside joints
    sq = ((uv - t) / W).square().sum(-1)
    return (sq * inside).sum() / inside.sum().clamp_min(1)


@dataclasses.dataclass(frozen=True)
class EgoWholeBodyConfig:
    """Monocular model settings.

    Attributes:
        num_joints: J.
        front_end: ``"resnet"`` (trunk + conv head) or ``"fisheye_vit"`` (tangent-patch ViT).
        trunk: ResNet trunk (``resnet`` front end).
        head_hidden: middle channels of the conv head.
        head_upsample: x2 upsampling stages of the head (maps at stride ``16 / 2**n``).
        vit: FisheyeViT settings (``fisheye_vit`` front end).
        init_beta: initial soft-argmax temperature (learnable per joint).
        depth_init: initial depth of the depth maps (metres).
        depth_kind: ``"range"`` (along the ray, any angle) or ``"z"`` (FRAME reference code).
        loss: ``"mse"`` or ``"l2"`` in the left camera frame.
        uv_weight: weight of the 2D soft-argmax term (0: the paper's 3D loss only).
        head_skips: the stride-4 head with skip connections (``resnet`` front end only).
        heatmap_ce_weight: weight of the heatmap cross-entropy term (0: none; ``resnet`` only).
        ce_sigma: standard deviation (cells) of its Gaussian targets.
        pose_branch: add the pooled-feature regression branch and its per-joint gate (module
            docstring; ``resnet`` front end only).
        branch_hidden: width of the branch's hidden layer.
    """

    num_joints: int = 15
    front_end: Literal["resnet", "fisheye_vit"] = "resnet"
    trunk: TrunkConfig = dataclasses.field(default_factory=TrunkConfig)
    head_hidden: int = 256
    head_upsample: int = 0
    vit: FisheyeViTConfig = dataclasses.field(default_factory=FisheyeViTConfig)
    init_beta: float = 1.0
    depth_init: float = 1.0
    depth_kind: Literal["range", "z"] = "range"
    loss: Literal["mse", "l2"] = "mse"
    uv_weight: float = 0.0
    head_skips: bool = False
    heatmap_ce_weight: float = 0.0
    ce_sigma: float = 1.0
    pose_branch: bool = False
    branch_hidden: int = 128


#: Initial gate logit of the pose branch: sigmoid(3) = 0.953 of the heatmap joint.
_GATE_INIT = 3.0


class PoseBranch(nn.Module):
    """Pooled features ``(B, C, h, w)`` -> per-joint direct estimate ``(B, J, 3)`` and gate
    ``(B, J, 1)`` in (0, 1) (the weight of the heatmap joint)."""

    def __init__(self, in_channels: int, num_joints: int, hidden: int) -> None:
        super().__init__()
        if isinstance(hidden, bool) or not isinstance(hidden, int) or hidden < 1:
            raise ValueError(f"branch_hidden: expected a positive integer, got {hidden!r}")
        self.num_joints = num_joints
        self.net = nn.Sequential(
            nn.Linear(in_channels, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 4 * num_joints)
        )
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)
        with torch.no_grad():
            last.bias.zero_()
            last.bias[3 * num_joints :] = _GATE_INIT

    def forward(self, features: Tensor) -> tuple[Tensor, Tensor]:
        J = self.num_joints
        out = self.net(features.mean((-2, -1)))
        return out[:, : 3 * J].unflatten(-1, (J, 3)), torch.sigmoid(out[:, 3 * J :])[..., None]


@register(EgoWholeBodyConfig, "egowholebody")
class EgoWholeBody(PoseModel):
    """See the module docstring. ``forward`` returns ``joints_cam (B, J, 3)``, ``uv (B, J, 2)``,
    ``depth (B, J)``, ``valid (B, J)`` and the maps ``heatmaps``/``depthmaps (B, J, h, w)``."""

    inputs: ClassVar[frozenset[str]] = frozenset({"images", "cameras"})
    targets: ClassVar[frozenset[str]] = frozenset({"joints_cam", "cameras"})
    amp_safe: ClassVar[bool] = True  # geometry in full precision (nn.precision)
    head: HeatmapDepthHead | SkipHeatmapDepthHead
    vit: FisheyeViT
    soft_argmax: LearnableSoftArgmax

    def __init__(self, config: EgoWholeBodyConfig | None = None) -> None:
        super().__init__()
        cfg = config or EgoWholeBodyConfig()
        if cfg.front_end not in ("resnet", "fisheye_vit"):
            raise ValueError(
                f"front_end: expected 'resnet' or 'fisheye_vit', got {cfg.front_end!r}"
            )
        self.config = cfg
        J = cfg.num_joints
        if cfg.front_end == "resnet":
            self.trunk = ResNetTrunk(cfg.trunk)
            hidden, d0 = cfg.head_hidden, cfg.depth_init
            if cfg.head_skips:
                c4, c8, c16 = self.trunk.pyramid_channels
                self.head = SkipHeatmapDepthHead((c4, c8, c16), J, hidden, 1, d0)
            else:
                c = self.trunk.out_channels
                self.head = HeatmapDepthHead(c, J, hidden, 1, d0, cfg.head_upsample)
            self.unproject = Unproject25D(J, cfg.init_beta, cfg.depth_kind)
            if cfg.pose_branch:
                self.branch = PoseBranch(self.trunk.out_channels, J, cfg.branch_hidden)
        else:
            if cfg.pose_branch or cfg.head_skips or cfg.heatmap_ce_weight:
                raise ValueError(
                    "pose_branch, head_skips, heatmap_ce_weight: only with front_end='resnet'"
                )
            self.vit = FisheyeViT(cfg.vit, J, cfg.depth_init)
            self.soft_argmax = LearnableSoftArgmax(J, cfg.init_beta)
        if not (math.isfinite(cfg.heatmap_ce_weight) and cfg.heatmap_ce_weight >= 0):
            raise ValueError(f"heatmap_ce_weight: expected >= 0, got {cfg.heatmap_ce_weight!r}")
        if not (math.isfinite(cfg.ce_sigma) and cfg.ce_sigma > 0):
            raise ValueError(f"ce_sigma: expected > 0, got {cfg.ce_sigma!r}")

    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        self.check_batch(batch)
        dtype = next(self.parameters()).dtype
        images = left_images(batch, dtype)  # (B, 3, H, W)
        cam = left_camera(batch).to(dtype)  # batch (B,)
        if (cam.width, cam.height) != (images.shape[-1], images.shape[-2]):
            raise ValueError(
                f"cameras: left camera is {cam.width}x{cam.height} but images are "
                f"{images.shape[-1]}x{images.shape[-2]} (FrameDataset(image_size=...) resizes both)"
            )
        kp, heat, depth = self.keypoints(images, cam)
        assert kp.probs is not None  # both front ends read soft-argmax distributions
        return {
            "joints_cam": kp.points,
            "uv": kp.uv,
            "depth": kp.depth,
            "valid": kp.valid,
            "heatmaps": heat,
            "depthmaps": depth,
            "probs": kp.probs,
        }

    # ------------------------------------------------------------------ tensor-level core
    def maps(self, images: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``resnet`` front end: ``images (B, 3, H, W)`` normalized -> heatmaps, depth maps
        ``(B, J, h, w)`` and the trunk's stride-16 features ``(B, C, H/16, W/16)``.

        The one place that picks the head (stride-4 with skips or the plain head), so every
        caller of the model (``forward``, the streaming step, exports) runs the same head.
        """
        if self.config.front_end != "resnet":
            raise ValueError("maps: only the 'resnet' front end has a trunk and a conv head")
        H, W = images.shape[-2:]
        s = ResNetTrunk.stride
        if H % s or W % s:
            raise ValueError(f"images: height and width must be multiples of {s}, got {H}x{W}")
        pyramid = self.trunk.pyramid(images)
        features = pyramid[-1]
        if isinstance(self.head, SkipHeatmapDepthHead):
            out = self.head(*pyramid)
        else:
            out = self.head(features)
        return out.heatmaps[:, 0], out.depthmaps[:, 0], features

    def keypoints(self, images: Tensor, camera: Any) -> tuple[Keypoints25D, Tensor, Tensor]:
        """``images (B, 3, H, W)`` normalized and the left ``camera`` (batch ``(B,)``) ->
        (:class:`~egogeom.keypoints.Keypoints25D` with ``points (B, J, 3)`` in L, the pose
        branch blended in when on; heatmaps, depth maps ``(B, J, h, w)``: token maps for
        ``fisheye_vit``)."""
        # The maps in the parameters' dtype under autocast too, the geometry outside it
        # (nn.precision).
        dtype = next(self.parameters()).dtype
        if self.config.front_end == "resnet":
            heat, depth, features = self.maps(images)
            heat, depth = heat.to(dtype), depth.to(dtype)
            with full_precision(heat.device):
                kp = self.unproject(camera, heat, depth)
            if self.config.pose_branch:
                direct, gate = self.branch(features)
                gate = gate.to(kp.points.dtype)
                blended = gate * kp.points + (1 - gate) * direct.to(kp.points.dtype)
                kp = kp._replace(points=blended)
            return kp, heat, depth
        vo = self.vit(images, camera)
        heat, depth = vo.heatmaps.to(dtype), vo.depthmaps.to(dtype)
        beta = self.soft_argmax.beta.to(heat.dtype)
        # token-centre pixels, row-major like the token grid
        with full_precision(heat.device):
            kp = unproject_cells(
                camera, heat, depth, vo.grid.centre_uv, beta, depth_kind=self.config.depth_kind
            )
        return kp, heat, depth

    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        loss, parts = joints_loss(out["joints_cam"], target_left_cam(batch), self.config.loss)
        cfg = self.config
        if cfg.uv_weight > 0 or cfg.heatmap_ce_weight > 0:
            size = batch["images"].shape[-1], batch["images"].shape[-2]
            target = projected_joints(batch)[:, LEFT]
        if cfg.uv_weight > 0:
            uv_loss = uv_error(out["uv"], target, size)
            loss = loss + cfg.uv_weight * uv_loss
            parts = {**parts, "loss": float(loss.detach()), "uv": float(uv_loss.detach())}
        if cfg.heatmap_ce_weight > 0:
            heat = out["heatmaps"]
            probs = out.get("probs")
            if probs is None:  # outputs of another forward: the distributions again
                _, probs = soft_argmax(heat, self.unproject.soft_argmax.beta.to(heat.dtype))
            ce = heatmap_cross_entropy(probs, target, size, cfg.ce_sigma)
            loss = loss + cfg.heatmap_ce_weight * ce
            parts = {**parts, "loss": float(loss.detach()), "ce": float(ce.detach())}
        return loss, parts

    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        return out["joints_cam"]
