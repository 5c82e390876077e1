"""The protocol every learner of ``egogeom_models`` follows, and small batch helpers.

A model is an ``nn.Module`` that reads a batch from :func:`egogeom.io.collate` (keys of
:class:`egogeom.io.FrameDataset` items, plus ``initial_cam`` from cached predictions) and
returns three things through three methods:

* ``forward(batch) -> dict[str, Tensor]``: raw outputs (any keys);
* ``loss(batch, out) -> (scalar, {name: float})``: the training objective and named parts for logs;
* ``predict_camera(batch, out) -> (B, J, 3)``: the final joints of the window's **last** frame in
  the **left** camera frame L (view 0).

Models read only the keys listed in ``inputs``; in particular they may use tracked (on-device)
poses (``T_world_middle_tracked``, ``T_world_cam_tracked``) and the rig (``T_middle_cam``), never
the ground-truth poses, which only targets and evaluation touch.

Batch conventions (after ``collate``): time-indexed tensors are ``(B, T, ...)``, view-indexed
``(B, T, V, ...)``; ``cameras`` is a camera batch of shape ``(B, V)``; view 0 is the left camera.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import torch
from torch import Tensor, nn

from egogeom._checks import check_trailing

__all__ = [
    "PoseModel",
    "LEFT",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "joints_loss",
    "check_batch",
    "last_frame",
    "left_camera",
    "left_images",
    "normalize_images",
    "target_left_cam",
    "projected_joints",
]

#: Index of the left camera on the view axis V (``FrameDataset(views=("left", "right"))``).
LEFT = 0

#: Per-channel statistics the torchvision ResNets were trained with (RGB, [0, 1] scale).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class PoseModel(nn.Module, ABC):
    """Abstract base of every model: forward, loss, and final joints in the left camera frame.

    Subclasses set ``inputs`` (the batch keys they read) and usually ``config`` (their dataclass
    config, which :func:`egogeom_models.registry.build_model` passes to the constructor).
    """

    #: Batch keys the model reads (targets excluded), e.g. ``{"images", "cameras"}``.
    inputs: ClassVar[frozenset[str]] = frozenset()
    #: Batch keys :meth:`loss` reads in addition (ground truth), e.g. ``{"joints_cam"}``.
    targets: ClassVar[frozenset[str]] = frozenset({"joints_cam"})
    #: Whether the model may train under mixed precision (``TrainConfig.precision``): its
    #: geometry (cameras, soft-argmax, rigid transforms) runs outside autocast on float32
    #: tensors (:func:`egogeom_models.nn.precision.full_precision`) and its outputs are float32.
    amp_safe: ClassVar[bool] = False

    config: Any

    @abstractmethod
    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        """Raw outputs of the model for a collated batch."""

    @abstractmethod
    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        """``(scalar loss, {part name: float})`` for ``out = self(batch)``."""

    @abstractmethod
    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        """``(B, J, 3)`` final joints of the window's last frame in the left camera frame L."""

    @torch.no_grad()
    def predict(self, batch: Mapping[str, Any]) -> Tensor:
        """``predict_camera(batch, self(batch))`` without gradients (the caller sets eval mode)."""
        return self.predict_camera(batch, self(batch))

    def check_batch(self, batch: Mapping[str, Any], with_targets: bool = False) -> None:
        """Raises ``KeyError`` naming the missing keys (inputs, and targets if asked)."""
        need = self.inputs | (self.targets if with_targets else frozenset())
        check_batch(batch, need, type(self).__name__)


# ---------------------------------------------------------------------------------- helpers
def check_batch(
    batch: Mapping[str, Any], keys: frozenset[str] | set[str], who: str = "model"
) -> None:
    """Raises ``KeyError`` when ``batch`` lacks some of ``keys`` (named, with what it has)."""
    missing = sorted(k for k in keys if k not in batch)
    if missing:
        raise KeyError(f"{who}: batch lacks keys {missing} (has {sorted(batch)})")


def last_frame(x: Tensor, name: str = "tensor") -> Tensor:
    """``(B, T, ...) -> (B, ...)``: the window's last frame (the one a model predicts)."""
    if not isinstance(x, Tensor) or x.ndim < 2:
        raise ValueError(
            f"{name}: expected a (B, T, ...) tensor, got {getattr(x, 'shape', type(x))}"
        )
    return x[:, -1]


def left_camera(batch: Mapping[str, Any]) -> Any:
    """The left cameras of a batch: ``cameras`` of batch shape (B, V) -> (B,)."""
    cams = batch["cameras"]
    if len(cams.batch_shape) != 2:
        raise ValueError(f"cameras: expected batch shape (B, V), got {tuple(cams.batch_shape)}")
    return cams[:, LEFT]


def normalize_images(images: Tensor, dtype: torch.dtype = torch.float32) -> Tensor:
    """uint8 (or [0, 1] float) ``(..., 3, H, W)`` -> float, ImageNet-normalized."""
    check_trailing("images", images, (3, None, None))
    x = images.to(dtype)
    if images.dtype == torch.uint8:
        x = x / 255.0
    mean = x.new_tensor(IMAGENET_MEAN)[:, None, None]
    std = x.new_tensor(IMAGENET_STD)[:, None, None]
    return (x - mean) / std


def left_images(batch: Mapping[str, Any], dtype: torch.dtype = torch.float32) -> Tensor:
    """``images (B, T, V, 3, H, W)`` -> last frame's left images ``(B, 3, H, W)``, normalized."""
    imgs = batch["images"]
    if imgs.ndim != 6:
        raise ValueError(f"images: expected shape (B, T, V, 3, H, W), got {tuple(imgs.shape)}")
    return normalize_images(imgs[:, -1, LEFT], dtype)


def target_left_cam(batch: Mapping[str, Any]) -> Tensor:
    """``(B, J, 3)`` ground-truth joints of the last frame in the left camera (``joints_cam``)."""
    gt = batch["joints_cam"]
    if gt.ndim != 5:
        raise ValueError(f"joints_cam: expected shape (B, T, V, J, 3), got {tuple(gt.shape)}")
    return gt[:, -1, LEFT]


def projected_joints(batch: Mapping[str, Any]) -> Tensor:
    """``(B, V, J, 2)`` the last frame's ground-truth joints projected by the batch's cameras.

    The 2D targets of heatmap and soft-argmax losses: ``cameras (B, V)`` (resized with the
    images) project ``joints_cam (B, T, V, J, 3)``, so the targets agree exactly with the camera
    a model unprojects through. NaN where the camera cannot project a joint (past its field of
    view); stored ``joints_2d`` holds a (0, 0) placeholder there, which must never be a target.
    Joints outside the image rectangle keep their (outside) pixels.
    """
    gt = batch["joints_cam"]
    if gt.ndim != 5:
        raise ValueError(f"joints_cam: expected shape (B, T, V, J, 3), got {tuple(gt.shape)}")
    cams = batch["cameras"]
    if tuple(cams.batch_shape) != tuple(gt.shape[:1]) + tuple(gt.shape[2:3]):
        raise ValueError(
            f"cameras: expected batch shape (B, V) = {(gt.shape[0], gt.shape[2])}, "
            f"got {tuple(cams.batch_shape)}"
        )
    uv, ok = cams.project(gt[:, -1].to(cams.dtype))
    return torch.where(ok[..., None], uv, torch.full_like(uv, float("nan")))


def joints_loss(pred: Tensor, target: Tensor, kind: str = "mse") -> tuple[Tensor, dict[str, float]]:
    """L2 joint loss between ``(B, J, 3)`` predictions and targets (same frame, metres).

    ``kind="mse"``: mean squared coordinate error (the paper's L2 loss); ``"l2"``: mean Euclidean
    joint error (MPJPE). Parts: ``{"loss", "mpjpe_mm"}`` as floats (a host sync, for logs).
    """
    if pred.shape != target.shape:
        raise ValueError(
            f"joints_loss: pred {tuple(pred.shape)} and target {tuple(target.shape)} differ"
        )
    diff = pred - target.to(pred.dtype)
    sq = diff.square().sum(-1)
    # sqrt with a safe argument: a zero error has a zero (not NaN) gradient.
    dist = torch.where(sq > 0, sq.clamp_min(1e-30).sqrt(), torch.zeros_like(sq))
    if kind == "mse":
        loss = diff.square().mean()
    elif kind == "l2":
        loss = dist.mean()
    else:
        raise ValueError(f"loss kind: expected 'mse' or 'l2', got {kind!r}")
    return loss, {"loss": float(loss.detach()), "mpjpe_mm": float(dist.detach().mean()) * 1000.0}
