"""EgoPoseFormer-style stereo model: pose proposal, then a deformable stereo refiner transformer.

Pipeline on the window's last stereo frame (``images (B, T, V, 3, H, W)``, ``cameras (B, V)``):

1. **features**: one :class:`~egogeom_models.nn.fpn.LightFPN` (ResNet-18 + light FPN, stride 4,
   128 channels) shared by the views, ``(B, V, D, H/4, W/4)``;
2. **stage 1, pose proposal**: every view's map average-pooled to ``pool x pool``, the views
   concatenated, an MLP -> J x 3 joints in the left camera L (image features are camera-relative),
   as a residual over a template (every joint ``init_depth`` metres along L's optical axis, so the
   first anchors project into the image); then mapped into the anchor frame X;
3. **stage 2, refiner**: ``layers`` transformer layers of width D on J joint queries (a learned
   embedding per joint). Each layer: query + positional MLP of the anchor (coordinates in X) ->
   :class:`~egogeom_models.models.deformable.DeformableStereoAttention` (each view's features
   sampled around the anchor's projection through that view's egogeom camera) -> self-attention
   over the joints -> FFN (post-norm residuals) -> a linear offset head, ``anchors += offset``
   (in X; the head starts at zero, so an untrained refiner returns its proposal). As in iterative
   box refinement, the next layer samples at the detached new anchors (``detach_anchors``).

Frames (``frame``, beyond the original, which works in the camera frame L): the space X where the
anchors and the offsets live, and from which each view's projection follows,
``T_cam_X[v] = inv(T_middle_cam[v]) @ T_middle_cam[L] @ inv(T_X_L)``, with ``T_X_L`` from
:func:`egogeom.frames.T_frame_left`: identity for ``"L"``, the rig's
``T_middle_cam[L]`` for ``"M"``, and for ``"F"`` the floor frame of the **tracked** device pose
``T_world_middle_tracked`` (:func:`egogeom.frames.floor_frame`). Ground-truth poses are never read.

Loss (deep supervision): the same joint loss (``"mse"`` or ``"l2"``) in X against the ground-truth
left-camera joints mapped by ``T_X_L``, on the proposal (weight ``proposal_weight``) and on every
refiner layer's output; :meth:`EgoPoseFormer.predict_camera` maps the last layer back to L.

Invariances (tested): L and M outputs do not depend on the world; F outputs (in L) are invariant to
a rotation about up plus a horizontal translation of the world and the device poses together.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar, Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from egogeom import se3
from egogeom.frames import RigFrame, T_frame_left, check_rig_frame, frame_to_views
from egogeom_models.base import LEFT, joints_loss, normalize_images
from egogeom_models.models.deformable import DeformableStereoAttention
from egogeom_models.models.in_frame import InFrameModel, target_in_frame, tracked_rig
from egogeom_models.nn.fpn import FPNConfig, LightFPN
from egogeom_models.nn.trunk import TrunkConfig
from egogeom_models.registry import register

__all__ = [
    "EgoPoseFormerConfig",
    "EgoPoseFormer",
    "RefinerLayer",
    "egoposeformer_config",
]

VIEWS = 2


@dataclasses.dataclass(frozen=True)
class EgoPoseFormerConfig:
    """EgoPoseFormer-style settings (defaults: the paper-sized model; see
    :func:`egoposeformer_config` for ``tiny``/``cpu``).

    Attributes:
        num_joints: J.
        frame: ``"L"`` (camera, the original), ``"M"`` (rig middle) or ``"F"`` (tracked floor
            frame): where anchors and offsets live.
        fpn: ResNet + light FPN (ResNet-18, 128 channels).
        pool: stage-1 pooling grid per view (``pool x pool`` cells).
        proposal_hidden: hidden widths of the proposal MLP.
        dim: refiner width D (a 1x1 conv maps the FPN channels to D when they differ).
        layers: refiner layers (3).
        heads: heads of the deformable and of the self-attention (4).
        points: sampling points per head and view (16).
        ffn: hidden width of the FFN.
        dropout: dropout in the refiner's residual branches.
        init_radius: initial ring radius of the sampling offsets, in feature cells.
        init_depth: distance along L's optical axis of the proposal template (metres).
        detach_anchors: the next layer samples at (and encodes) detached anchors.
        proposal_weight: weight of the proposal's loss next to each layer's (weight 1).
        loss: ``"mse"`` or ``"l2"`` in X; up, floor_height: define F.
    """

    num_joints: int = 15
    frame: RigFrame = "L"
    fpn: FPNConfig = dataclasses.field(default_factory=FPNConfig)
    pool: int = 4
    proposal_hidden: tuple[int, ...] = (512,)
    dim: int = 128
    layers: int = 3
    heads: int = 4
    points: int = 16
    ffn: int = 512
    dropout: float = 0.0
    init_radius: float = 2.0
    init_depth: float = 1.0
    detach_anchors: bool = True
    proposal_weight: float = 1.0
    loss: Literal["mse", "l2"] = "mse"
    up: Literal["y", "z"] = "y"
    floor_height: float = 0.0


def egoposeformer_config(preset: str = "paper", **changes: Any) -> EgoPoseFormerConfig:
    """The named size: ``"paper"`` (ResNet-18, FPN 128, 3 x 128 refiner, 4 heads, 16 points),
    ``"cpu"`` (width-16 ResNet, one block per stage, 64 wide, 8 points) or ``"tiny"`` (width-8
    ResNet, 16 wide, 2 layers, 2 heads, 4 points: tests and smoke runs); ``changes`` override
    fields."""
    if preset == "paper":
        cfg = EgoPoseFormerConfig()
    elif preset == "cpu":
        cfg = EgoPoseFormerConfig(
            fpn=FPNConfig(TrunkConfig("resnet18", width=16, blocks=(1, 1, 1)), 1, 64),
            pool=4,
            proposal_hidden=(256,),
            dim=64,
            layers=3,
            heads=4,
            points=8,
            ffn=128,
        )
    elif preset == "tiny":
        cfg = EgoPoseFormerConfig(
            fpn=FPNConfig(TrunkConfig("resnet18", width=8, blocks=(1, 1, 1)), 1, 16),
            pool=2,
            proposal_hidden=(64,),
            dim=16,
            layers=2,
            heads=2,
            points=4,
            ffn=32,
        )
    else:
        raise ValueError(f"preset: expected 'tiny', 'cpu' or 'paper', got {preset!r}")
    return dataclasses.replace(cfg, **changes)


class RefinerLayer(nn.Module):
    """One refiner layer: deformable stereo cross-attention, self-attention over joints, FFN,
    offset head. ``forward(query, anchors, features, cameras, T_cam_X) -> (query, anchors,
    sampling pixels, validity)``."""

    def __init__(
        self,
        dim: int,
        views: int,
        heads: int,
        points: int,
        ffn: int,
        dropout: float = 0.0,
        init_radius: float = 2.0,
    ) -> None:
        super().__init__()
        self.pos = nn.Sequential(nn.Linear(3, dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))
        self.cross = DeformableStereoAttention(dim, views, heads, points, init_radius)
        self.self_attn = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.ffn = nn.Sequential(nn.Linear(dim, ffn), nn.GELU(), nn.Linear(ffn, dim))
        self.norms = nn.ModuleList(nn.LayerNorm(dim) for _ in range(3))
        self.drop = nn.Dropout(dropout)
        self.offset = nn.Linear(dim, 3)
        nn.init.zeros_(self.offset.weight)
        nn.init.zeros_(self.offset.bias)

    def forward(
        self, query: Tensor, anchors: Tensor, features: Tensor, cameras: Any, T_cam_X: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        pos = self.pos(anchors)
        att, loc, ok = self.cross(query + pos, anchors, features, cameras, T_cam_X)
        q = self.norms[0](query + self.drop(att))
        x = q + pos
        q = self.norms[1](q + self.drop(self.self_attn(x, x, q, need_weights=False)[0]))
        q = self.norms[2](q + self.drop(self.ffn(q)))
        return q, anchors + self.offset(q), loc, ok


@register(EgoPoseFormerConfig, "egoposeformer")
class EgoPoseFormer(InFrameModel):
    """See the module docstring. ``forward`` returns ``joints_frame (B, J, 3)`` (last layer, in X),
    ``layers_frame (B, 1 + layers, J, 3)`` (proposal then each layer, in X), ``proposal_cam
    (B, J, 3)`` (in L), ``T_frame_L (B, 4, 4)``, ``T_cam_frame (B, V, 4, 4)`` and the last layer's
    ``sampling_uv (B, V, J, heads, P, 2)`` / ``sampling_valid (B, V, J, heads, P)``."""

    inputs: ClassVar[frozenset[str]] = frozenset(
        {"images", "cameras", "T_world_middle_tracked", "T_middle_cam"}
    )

    def __init__(self, config: EgoPoseFormerConfig | None = None) -> None:
        super().__init__()
        cfg = config or EgoPoseFormerConfig()
        check_rig_frame("frame", cfg.frame)
        if cfg.loss not in ("mse", "l2"):
            raise ValueError(f"loss: expected 'mse' or 'l2', got {cfg.loss!r}")
        sizes = (cfg.num_joints, cfg.pool, cfg.dim, cfg.layers, cfg.heads, cfg.points, cfg.ffn)
        if any(not isinstance(s, int) or s < 1 for s in (*sizes, *cfg.proposal_hidden)):
            raise ValueError(f"sizes: expected positive integers, got {cfg}")
        self.config = cfg
        J, D = cfg.num_joints, cfg.dim
        self.fpn = LightFPN(cfg.fpn)
        c = self.fpn.out_channels
        self.proj = nn.Identity() if c == D else nn.Conv2d(c, D, 1)
        layers: list[nn.Module] = []
        n_in = VIEWS * D * cfg.pool * cfg.pool
        for hdim in cfg.proposal_hidden:
            layers += [nn.Linear(n_in, hdim), nn.ReLU(inplace=True)]
            n_in = hdim
        last = nn.Linear(n_in, 3 * J)
        nn.init.zeros_(last.bias)
        nn.init.normal_(last.weight, std=1e-3)
        self.proposal = nn.Sequential(*layers, last)
        template = torch.zeros(J, 3)
        template[:, 2] = cfg.init_depth
        self.register_buffer("template", template)
        self.joint_embed = nn.Parameter(torch.randn(J, D) * 0.02)
        self.refiner = nn.ModuleList(
            RefinerLayer(D, VIEWS, cfg.heads, cfg.points, cfg.ffn, cfg.dropout, cfg.init_radius)
            for _ in range(cfg.layers)
        )

    # ------------------------------------------------------------------ pieces
    def features(self, images: Tensor) -> Tensor:
        """``(B, V, 3, H, W)`` normalized -> ``(B, V, D, H/4, W/4)``."""
        B, V = images.shape[:2]
        f = self.proj(self.fpn(images.flatten(0, 1)))
        return f.view(B, V, *f.shape[1:])

    def frames(self, batch: Mapping[str, Any], dtype: torch.dtype) -> tuple[Tensor, Tensor]:
        """``T_frame_L (B, 4, 4)`` and ``T_cam_frame (B, V, 4, 4)`` from tracked poses and rig."""
        cfg = self.config
        T_wm, T_mc = tracked_rig(batch, dtype)
        if T_mc.ndim != 4 or T_mc.shape[1:] != (VIEWS, 4, 4):
            raise ValueError(
                f"T_middle_cam: expected shape (B, {VIEWS}, 4, 4), got {tuple(T_mc.shape)}"
            )
        T_X_L, _ = T_frame_left(cfg.frame, T_wm, T_mc[:, LEFT], cfg.up, cfg.floor_height)
        return T_X_L, frame_to_views(T_X_L, T_mc)

    def refine(
        self, anchors: Tensor, features: Tensor, cameras: Any, T_cam_X: Tensor
    ) -> tuple[list[Tensor], Tensor, Tensor]:
        """Stage 2 on anchors ``(B, J, 3)`` in X: each layer's joints, last samples, validity."""
        B = anchors.shape[0]
        q = self.joint_embed.to(features.dtype).expand(B, -1, -1)
        outs = []
        loc = ok = anchors.new_zeros(0)
        for layer in self.refiner:
            a_in = anchors.detach() if self.config.detach_anchors else anchors
            q, anchors, loc, ok = layer(q, a_in, features, cameras, T_cam_X)
            outs.append(anchors)
        return outs, loc, ok

    # ------------------------------------------------------------------ protocol
    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        self.check_batch(batch)
        cfg = self.config
        dtype = self.joint_embed.dtype
        imgs = batch["images"]
        if imgs.ndim != 6 or imgs.shape[2] != VIEWS or imgs.shape[3] != 3:
            raise ValueError(
                f"images: expected shape (B, T, {VIEWS}, 3, H, W) (left, right), "
                f"got {tuple(imgs.shape)}"
            )
        images = normalize_images(imgs[:, -1], dtype)  # (B, V, 3, H, W)
        cams = batch["cameras"]
        if tuple(cams.batch_shape) != tuple(imgs.shape[:1]) + (VIEWS,):
            raise ValueError(
                f"cameras: expected batch shape (B, {VIEWS}), got {tuple(cams.batch_shape)}"
            )
        if (cams.width, cams.height) != (images.shape[-1], images.shape[-2]):
            raise ValueError(
                f"cameras: {cams.width}x{cams.height} but images are "
                f"{images.shape[-1]}x{images.shape[-2]} (FrameDataset(image_size=...) resizes both)"
            )
        cams = cams.to(dtype)
        feats = self.features(images)
        B = feats.shape[0]
        T_X_L, T_cam_X = self.frames(batch, dtype)
        pooled = F.adaptive_avg_pool2d(feats.flatten(0, 1), cfg.pool).reshape(B, -1)
        proposal_cam = self.template + self.proposal(pooled).view(B, cfg.num_joints, 3)
        anchors = se3.transform_points(T_X_L, proposal_cam)
        outs, loc, ok = self.refine(anchors, feats, cams, T_cam_X)
        return {
            "joints_frame": outs[-1],
            "layers_frame": torch.stack([anchors, *outs], 1),
            "proposal_cam": proposal_cam,
            "T_frame_L": T_X_L,
            "T_cam_frame": T_cam_X,
            "sampling_uv": loc,
            "sampling_valid": ok,
        }

    def layer_losses(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        """``(1 + layers,)`` unweighted losses of the proposal and of every refiner layer (in X)."""
        layers = out["layers_frame"]
        target = target_in_frame(batch, out["T_frame_L"]).to(layers.dtype)
        diff = layers - target[:, None]
        if self.config.loss == "mse":
            return diff.square().mean((0, 2, 3))
        sq = diff.square().sum(-1)
        dist = torch.where(sq > 0, sq.clamp_min(1e-30).sqrt(), torch.zeros_like(sq))
        return dist.mean((0, 2))

    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        per = self.layer_losses(batch, out)
        w = torch.ones_like(per)
        w[0] = self.config.proposal_weight
        total = (w * per).sum()
        target = target_in_frame(batch, out["T_frame_L"]).to(per.dtype)
        _, final = joints_loss(out["joints_frame"], target, self.config.loss)
        parts = {"loss": float(total.detach()), "mpjpe_mm": final["mpjpe_mm"]}
        vals = per.detach().tolist()
        parts["loss_proposal"] = vals[0]
        for i, v in enumerate(vals[1:], 1):
            parts[f"loss_layer{i}"] = v
        return total, parts
