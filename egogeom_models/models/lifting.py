"""Stereo-heatmap lifting autoencoder (xR-EgoPose style, as UnrealEgo and EgoGlass use it).

The stereo 2D heatmaps ``(B, V, J, h, w)`` of a heatmap network are lifted to 3D joints:

* encoder: the ``V * J`` maps stacked on channels -> ``len(enc_channels)`` Conv4x4/stride 2 +
  LeakyReLU layers -> flatten -> FC(``fc_hidden``) -> FC to the bottleneck ``z`` (``latent``);
* pose decoder: ``z`` -> FC(``pose_hidden``) x 2 -> ``J * 3``: joints in the **left camera
  frame** L, metres (as the FRAME paper adapted the baselines: camera-frame output, not
  root-relative);
* heatmap-reconstruction decoder: ``z`` -> FC -> the encoder's last grid -> ConvTranspose4x4
  stride 2 layers (mirror of the encoder) -> the ``V * J`` input maps.

Losses (:func:`lifting_loss`): MPJPE in L, a bone-direction cosine term over the skeleton's
``(parent, child)`` bones (:func:`bone_cosine_loss`) and the MSE of the reconstructed heatmaps
against the lifter's input.

:class:`TwoStageLifter` is the :class:`~egogeom_models.base.PoseModel` shared by the EgoGlass and
UnrealEgo baselines: a heatmap network (given by the subclass) + this autoencoder, and the
two-stage training of their papers as the config switch ``stage``:

* ``"heatmap"`` (stage 1): only the heatmap network trains, MSE to Gaussian targets at the
  ground truth projected by the batch's cameras
  (:func:`~egogeom_models.models.heatmap2d.gaussian_heatmaps`); the lifter is
  frozen (its outputs still exist, so evaluation runs);
* ``"lifting"`` (stage 2): the heatmap network is frozen (no gradients, kept in eval mode so its
  BatchNorm statistics stay those of stage 1) and the lifter trains on its predicted heatmaps;
  ``heatmap_weights`` names the stage-1 checkpoint whose ``heatmap.*`` weights are loaded;
* ``"joint"``: everything trains on the sum of both objectives (an optional end-to-end
  fine-tuning; not one of the papers' two stages).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, Literal, NamedTuple

import torch
from torch import Tensor, nn

from egogeom._numeric import safe_norm
from egogeom.skeleton import get_joint_set
from egogeom_models.base import PoseModel, normalize_images, projected_joints, target_left_cam
from egogeom_models.models.heatmap2d import gaussian_heatmaps, heatmap_mse
from egogeom_models.nn.trunk import TrunkConfig

__all__ = [
    "LiftingConfig",
    "LiftingAutoencoder",
    "LiftingOutput",
    "HeatmapLiftingConfig",
    "TwoStageLifter",
    "Stage",
    "bone_cosine_loss",
    "lifting_loss",
    "mpjpe",
    "PRESET_SIZES",
    "preset_fields",
]

Stage = Literal["heatmap", "lifting", "joint"]
_STAGES = ("heatmap", "lifting", "joint")


# ---------------------------------------------------------------------------------- losses
def mpjpe(pred: Tensor, target: Tensor) -> Tensor:
    """Mean per-joint position error (same units as the inputs) of ``(..., J, 3)`` joints."""
    if pred.shape != target.shape:
        raise ValueError(f"mpjpe: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ")
    return safe_norm(pred - target.to(pred.dtype)).mean()


def bone_cosine_loss(pred: Tensor, target: Tensor, bones: Sequence[tuple[int, int]]) -> Tensor:
    """``mean over bones of 1 - cos(b_pred, b_gt)``, ``b = x[child] - x[parent]``.

    0 when every predicted bone points like the ground truth's (any lengths), up to 2 when
    opposite. A zero-length bone has cosine 0 (a safe denominator, no NaN).

    Args:
        pred, target: ``(..., J, 3)`` joints; bones: ``(parent, child)`` index pairs.
    """
    if pred.shape != target.shape:
        raise ValueError(
            f"bone_cosine_loss: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ"
        )
    if len(bones) == 0:
        raise ValueError("bones: expected at least one (parent, child) pair")
    idx = torch.as_tensor(bones, dtype=torch.long, device=pred.device)  # (K, 2)
    tgt = target.to(pred.dtype)
    bp = pred[..., idx[:, 1], :] - pred[..., idx[:, 0], :]
    bt = tgt[..., idx[:, 1], :] - tgt[..., idx[:, 0], :]
    denom = safe_norm(bp) * safe_norm(bt)
    ok = denom > 0
    cos = torch.where(ok, (bp * bt).sum(-1) / torch.where(ok, denom, torch.ones_like(denom)), 0.0)
    return (1.0 - cos).mean()


# ---------------------------------------------------------------------------------- autoencoder
@dataclasses.dataclass(frozen=True)
class LiftingConfig:
    """Lifting autoencoder settings and loss weights.

    Attributes:
        enc_channels: widths of the stride-2 conv layers (the heatmap size must be divisible by
            ``2 ** len(enc_channels)``).
        fc_hidden: width of the FC layer around the bottleneck (encoder and heatmap decoder).
        latent: bottleneck size (20 as in xR-EgoPose).
        pose_hidden: width of the two FC layers of the pose decoder.
        w_pose, w_cos, w_recon: weights of MPJPE (metres), bone cosine and heatmap
            reconstruction MSE in :func:`lifting_loss`.
    """

    enc_channels: tuple[int, ...] = (64, 128, 256, 512)
    fc_hidden: int = 512
    latent: int = 20
    pose_hidden: int = 32
    w_pose: float = 1.0
    w_cos: float = 0.1
    w_recon: float = 100.0


class LiftingOutput(NamedTuple):
    """Output of :class:`LiftingAutoencoder`.

    Attributes:
        joints: ``(B, J, 3)`` joints in the left camera frame (metres).
        recon: ``(B, V, J, h, w)`` reconstructed heatmaps.
        latent: ``(B, latent)`` bottleneck.
    """

    joints: Tensor
    recon: Tensor
    latent: Tensor


class LiftingAutoencoder(nn.Module):
    """``(B, V, J, h, w)`` heatmaps -> :class:`LiftingOutput` (see the module docstring).

    Args:
        views: V; num_joints: J; heatmap_size: ``(w, h)``; config: :class:`LiftingConfig`.
    """

    def __init__(
        self,
        views: int,
        num_joints: int,
        heatmap_size: Sequence[int] = (64, 64),
        config: LiftingConfig | None = None,
    ) -> None:
        super().__init__()
        cfg = config or LiftingConfig()
        w, h = (int(s) for s in heatmap_size)
        n = len(cfg.enc_channels)
        if n < 1 or w % 2**n or h % 2**n:
            raise ValueError(
                f"heatmap_size: {w}x{h} must be divisible by 2**len(enc_channels) = {2**n}"
            )
        self.views, self.num_joints, self.heatmap_size, self.config = views, num_joints, (w, h), cfg
        cin = views * num_joints
        enc: list[nn.Module] = []
        c = cin
        for co in cfg.enc_channels:
            enc += [nn.Conv2d(c, co, 4, 2, 1), nn.LeakyReLU(0.2, inplace=True)]
            c = co
        self._grid = (c, h // 2**n, w // 2**n)
        flat = math.prod(self._grid)
        self.encoder = nn.Sequential(
            *enc,
            nn.Flatten(),
            nn.Linear(flat, cfg.fc_hidden),
            nn.LeakyReLU(0.2, inplace=True),
            nn.Linear(cfg.fc_hidden, cfg.latent),
        )
        self.pose_decoder = nn.Sequential(
            nn.Linear(cfg.latent, cfg.pose_hidden),
            nn.LeakyReLU(0.2, inplace=True),
            nn.Linear(cfg.pose_hidden, cfg.pose_hidden),
            nn.LeakyReLU(0.2, inplace=True),
            nn.Linear(cfg.pose_hidden, num_joints * 3),
        )
        dec: list[nn.Module] = [
            nn.Linear(cfg.latent, cfg.fc_hidden),
            nn.LeakyReLU(0.2, inplace=True),
            nn.Linear(cfg.fc_hidden, flat),
            nn.LeakyReLU(0.2, inplace=True),
            nn.Unflatten(1, self._grid),
        ]
        widths = list(cfg.enc_channels[::-1][1:]) + [cin]
        for i, co in enumerate(widths):
            dec.append(nn.ConvTranspose2d(c, co, 4, 2, 1))
            if i < len(widths) - 1:
                dec.append(nn.LeakyReLU(0.2, inplace=True))
            c = co
        self.heatmap_decoder = nn.Sequential(*dec)

    def forward(self, heatmaps: Tensor) -> LiftingOutput:
        V, J, (w, h) = self.views, self.num_joints, self.heatmap_size
        if heatmaps.ndim != 5 or tuple(heatmaps.shape[1:]) != (V, J, h, w):
            raise ValueError(
                f"heatmaps: expected shape (B, V={V}, J={J}, h={h}, w={w}), "
                f"got {tuple(heatmaps.shape)}"
            )
        B = heatmaps.shape[0]
        z = self.encoder(heatmaps.flatten(1, 2))
        joints = self.pose_decoder(z).view(B, J, 3)
        recon = self.heatmap_decoder(z).view(B, V, J, h, w)
        return LiftingOutput(joints, recon, z)


def lifting_loss(
    joints: Tensor,
    target: Tensor,
    recon: Tensor,
    heatmaps: Tensor,
    bones: Sequence[tuple[int, int]],
    config: LiftingConfig,
) -> tuple[Tensor, dict[str, Tensor]]:
    """``w_pose * MPJPE + w_cos * bone cosine + w_recon * MSE(recon, heatmaps)``.

    Args:
        joints, target: ``(B, J, 3)`` prediction and ground truth (left camera frame, metres).
        recon, heatmaps: ``(B, V, J, h, w)`` reconstruction and the lifter's (detached) input.
        bones: skeleton bones; config: the weights.

    Returns:
        the scalar loss and its unweighted parts ``{"mpjpe", "bone_cos", "recon"}`` (tensors).
    """
    parts = {
        "mpjpe": mpjpe(joints, target),
        "bone_cos": bone_cosine_loss(joints, target, bones),
        "recon": heatmap_mse(recon, heatmaps.detach()),
    }
    total = (
        config.w_pose * parts["mpjpe"]
        + config.w_cos * parts["bone_cos"]
        + config.w_recon * parts["recon"]
    )
    return total, parts


# ---------------------------------------------------------------------------------- model base
@dataclasses.dataclass(frozen=True)
class HeatmapLiftingConfig:
    """Settings shared by the EgoGlass and UnrealEgo baselines.

    Attributes:
        num_joints: J (15, MO2CAP2).
        jointset: name of the :mod:`egogeom.skeleton` joint set whose bones the cosine term uses.
        trunk: ResNet trunk (ResNet-18 in both papers).
        heatmap_size: ``(w, h)`` of the heatmaps = image size / 4 (64 x 64 for 256 x 256).
        sigma: Gaussian target standard deviation, in heatmap cells.
        w_heatmap: weight of the heatmap MSE (stage 1 and ``joint``).
        lifter: :class:`LiftingConfig`.
        stage: ``"heatmap"`` | ``"lifting"`` | ``"joint"`` (see :mod:`.lifting`).
        heatmap_weights: optional stage-1 checkpoint (training checkpoint or state dict) whose
            ``heatmap.*`` entries are loaded into the heatmap network at construction.
    """

    num_joints: int = 15
    jointset: str = "mo2cap2"
    trunk: TrunkConfig = dataclasses.field(default_factory=lambda: TrunkConfig("resnet18"))
    heatmap_size: tuple[int, int] = (64, 64)
    sigma: float = 2.0
    w_heatmap: float = 100.0
    lifter: LiftingConfig = dataclasses.field(default_factory=LiftingConfig)
    stage: Stage = "heatmap"
    heatmap_weights: str | None = None


class TwoStageLifter(PoseModel):
    """A stereo heatmap network (``self.heatmap``) + :class:`LiftingAutoencoder` (``self.lifter``).

    ``self.heatmap`` maps normalized images ``(B, V, 3, H, W)`` to heatmaps ``(B, V, J, H/4,
    W/4)``. ``forward`` returns ``heatmaps (B, V, J, h, w)``, ``joints_cam (B, J, 3)`` (left
    camera frame), ``recon (B, V, J, h, w)`` and ``latent (B, latent)``.
    """

    inputs: ClassVar[frozenset[str]] = frozenset({"images"})
    targets: ClassVar[frozenset[str]] = frozenset({"joints_cam", "cameras"})
    views: ClassVar[int] = 2
    config: HeatmapLiftingConfig

    def __init__(self, config: HeatmapLiftingConfig, heatmap: nn.Module) -> None:
        super().__init__()
        if config.stage not in _STAGES:
            raise ValueError(f"stage: expected one of {_STAGES}, got {config.stage!r}")
        js = get_joint_set(config.jointset)
        if len(js) != config.num_joints:
            raise ValueError(
                f"jointset: {config.jointset!r} has {len(js)} joints, num_joints is "
                f"{config.num_joints}"
            )
        self.config = config
        self.bones = js.bones
        self.heatmap = heatmap
        self.lifter = LiftingAutoencoder(
            self.views, config.num_joints, config.heatmap_size, config.lifter
        )
        if config.heatmap_weights is not None:
            self.load_heatmap_weights(config.heatmap_weights)
        # Each stage optimizes only what it trains (the loop collects requires_grad parameters).
        frozen = {"heatmap": self.lifter, "lifting": self.heatmap}.get(config.stage)
        if frozen is not None:
            frozen.requires_grad_(False)

    def load_heatmap_weights(self, path: str | os.PathLike[str]) -> None:
        """Loads the ``heatmap.*`` weights of a checkpoint (``{"model": state}``) or state dict."""
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"heatmap_weights: no such file {path!r}")
        blob = torch.load(path, map_location="cpu", weights_only=True)
        state = blob.get("model", blob) if isinstance(blob, dict) else None
        if not isinstance(state, dict):
            raise ValueError(f"heatmap_weights: {path!r} holds no state dict")
        mine = {k[len("heatmap.") :]: v for k, v in state.items() if k.startswith("heatmap.")}
        if not mine:
            raise ValueError(f"heatmap_weights: {path!r} has no 'heatmap.*' entries")
        self.heatmap.load_state_dict(mine)

    def train(self, mode: bool = True) -> TwoStageLifter:
        super().train(mode)
        if self.config.stage == "lifting":
            self.heatmap.eval()  # frozen: keep stage 1's BatchNorm statistics
        return self

    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        self.check_batch(batch)
        imgs = batch["images"]
        if imgs.ndim != 6 or imgs.shape[2] != self.views:
            raise ValueError(
                f"images: expected shape (B, T, V={self.views}, 3, H, W), got {tuple(imgs.shape)}"
            )
        dtype = next(self.parameters()).dtype
        x = normalize_images(imgs[:, -1], dtype)  # (B, V, 3, H, W)
        H, W = x.shape[-2:]
        w, h = self.config.heatmap_size
        if (W, H) != (4 * w, 4 * h):
            raise ValueError(
                f"images: {W}x{H} does not match heatmap_size {w}x{h} (images must be 4x the "
                "heatmaps: set heatmap_size = image size / 4)"
            )
        if self.config.stage == "lifting":
            with torch.no_grad():
                maps = self.heatmap(x)
        else:
            maps = self.heatmap(x)
        lift_in = maps.detach() if self.config.stage == "heatmap" else maps
        lo = self.lifter(lift_in)
        return {"heatmaps": maps, "joints_cam": lo.joints, "recon": lo.recon, "latent": lo.latent}

    def heatmap_targets(self, batch: Mapping[str, Any], like: Tensor) -> Tensor:
        """``(B, V, J, h, w)`` Gaussian targets at the last frame's projected ground truth
        (:func:`~egogeom_models.base.projected_joints`; all-zero maps where a joint does not
        project)."""
        uv = projected_joints(batch).to(like.dtype)  # (B, V, J, 2) pixels
        W, H = batch["images"].shape[-1], batch["images"].shape[-2]
        return gaussian_heatmaps(uv, self.config.heatmap_size, (W, H), self.config.sigma)

    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        stage = self.config.stage
        maps = out["heatmaps"]
        total = maps.new_zeros(())
        parts: dict[str, float] = {}
        if stage in ("heatmap", "joint"):
            hm = heatmap_mse(maps, self.heatmap_targets(batch, maps))
            total = total + self.config.w_heatmap * hm
            parts["heatmap"] = float(hm.detach())
        target = target_left_cam(batch)
        if stage in ("lifting", "joint"):
            lift, lp = lifting_loss(
                out["joints_cam"], target, out["recon"], maps, self.bones, self.config.lifter
            )
            total = total + lift
            parts.update(bone_cos=float(lp["bone_cos"].detach()), recon=float(lp["recon"].detach()))
            parts["mpjpe_mm"] = float(lp["mpjpe"].detach()) * 1000.0
        else:
            parts["mpjpe_mm"] = float(mpjpe(out["joints_cam"].detach(), target)) * 1000.0
        parts["loss"] = float(total.detach())
        return total, parts

    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        return out["joints_cam"]


# ---------------------------------------------------------------------------------- presets
#: Sizes of the ``tiny`` / ``cpu`` / ``paper`` presets; images are 4x the heatmaps, the same
#: input sizes as FRAME's presets of :mod:`egogeom_models.config`.
PRESET_SIZES: dict[str, dict[str, Any]] = {
    "tiny": dict(
        trunk=TrunkConfig("resnet18", width=16, blocks=(1, 1, 1)),
        heatmap_size=(16, 12),  # 64 x 48 images, the FRAME tiny preset's
        sigma=1.0,
        lifter=LiftingConfig(enc_channels=(16, 32), fc_hidden=64),
    ),
    "cpu": dict(
        trunk=TrunkConfig("resnet18", width=32, blocks=(1, 1, 1)),
        heatmap_size=(24, 24),  # 96 x 96 images, the FRAME cpu preset's
        sigma=1.5,
        lifter=LiftingConfig(enc_channels=(32, 64, 128), fc_hidden=128),
    ),
    "paper": dict(
        trunk=TrunkConfig("resnet18"),
        heatmap_size=(64, 64),
        sigma=2.0,
        lifter=LiftingConfig(),
    ),
}


def preset_fields(name: str) -> dict[str, Any]:
    """The :class:`HeatmapLiftingConfig` fields of preset ``tiny``, ``cpu`` or ``paper``."""
    if name not in PRESET_SIZES:
        raise ValueError(f"preset: expected one of {sorted(PRESET_SIZES)}, got {name!r}")
    return dict(PRESET_SIZES[name])
