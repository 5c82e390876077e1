"""MLP refiner of a first-stage prediction in a chosen frame: L, M or F (paper Tab. "monocular").

The initial prediction ``initial_cam`` (the left camera's joints J x 3, cached by cross-training)
is rototranslated into the frame ``frame``:

* ``"L"``: the left camera itself (identity);
* ``"M"``: the rig's middle frame, ``T_M_L = T_middle_cam[left]`` (fixed rig extrinsics);
* ``"F"``: the floor frame of the **tracked** middle pose,
  ``T_F_L = inv(floor_frame(T_world_middle_tracked)) @ T_world_middle_tracked @ T_middle_cam[left]``
  (:func:`egogeom.frames.floor_frame`); ground-truth poses are never read.

An MLP maps the flattened joints (plus, with ``condition=True``, 12 numbers of a relative pose) to
a residual: ``refined = initial + MLP(...)`` in that frame (the last layer starts at zero, so an
untrained refiner returns its input). The loss compares with the ground-truth left-camera joints
mapped by the same tracked transform; :meth:`Refiner.predict_camera` maps back to L.

Conditioning (rows ``L+`` / ``F+``, beyond the paper): the top three rows of
``T_L_F`` in L (where the floor and gravity are, seen from the camera), ``T_F_L`` in F (the
camera's height, pitch and roll above the floor) and ``T_M_F`` in M (the floor seen from M).

Invariances (tested): L and M outputs do not depend on the world at all; F (and every
conditioned variant) is invariant to the world motions that keep the floor plane and up, i.e. a
rotation about up plus a horizontal translation, but not to a vertical shift (the floor stays at
``floor_height``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar, Literal

import torch
from torch import Tensor

from egogeom import frames, se3
from egogeom_models.base import (
    LEFT,
    PoseModel,
    joints_loss,
    last_frame,
    target_left_cam,
)
from egogeom_models.nn.mlp import mlp, mlp_dtype
from egogeom_models.registry import register

__all__ = ["RefinerConfig", "Refiner", "frame_from_left"]

Frame = Literal["L", "M", "F"]


@dataclasses.dataclass(frozen=True)
class RefinerConfig:
    """Refiner settings.

    Attributes:
        frame: the refinement frame ``"L"``, ``"M"`` or ``"F"``.
        condition: also feed the 12 numbers of the relative pose of the other frame
            (``T_L_F`` in L, ``T_F_L`` in F, ``T_M_F`` in M).
        num_joints: J.
        hidden: hidden layer widths of the MLP.
        dropout: dropout after each hidden activation.
        residual: predict a correction added to the input (True) or the joints directly.
        loss: ``"mse"`` (squared coordinate error) or ``"l2"`` (mean joint distance).
        up: world up axis of the floor frame; floor_height: the floor along up.
    """

    frame: Frame = "F"
    condition: bool = False
    num_joints: int = 15
    hidden: tuple[int, ...] = (512, 512)
    dropout: float = 0.0
    residual: bool = True
    loss: Literal["mse", "l2"] = "mse"
    up: Literal["y", "z"] = "y"
    floor_height: float = 0.0


def frame_from_left(
    frame: Frame,
    T_world_middle: Tensor,
    T_middle_left: Tensor,
    up: str = "y",
    floor_height: float = 0.0,
) -> tuple[Tensor, Tensor]:
    """``(T_frame_L, T_other)``: the transform from L to ``frame`` and the conditioning pose.

    Args:
        frame: ``"L"``, ``"M"`` or ``"F"``.
        T_world_middle: ``(..., 4, 4)`` tracked pose of M.
        T_middle_left: ``(..., 4, 4)`` the rig's ``T_middle_cam`` of the left camera.
        up, floor_height: define F (:func:`egogeom.frames.floor_frame`).

    Returns:
        ``T_frame_L (..., 4, 4)`` and the conditioning pose ``(..., 4, 4)``: ``T_L_F`` for L,
        ``T_M_F`` for M, ``T_F_L`` for F.
    """
    T_world_left = se3.compose(T_world_middle, T_middle_left.to(T_world_middle.dtype))
    T_world_floor = frames.floor_frame(T_world_middle, up, floor_height, check=False)
    T_floor_left = se3.compose(se3.inverse(T_world_floor), T_world_left)
    if frame == "L":
        eye = torch.eye(4, dtype=T_world_left.dtype, device=T_world_left.device)
        return eye.expand_as(T_world_left), se3.inverse(T_floor_left)
    if frame == "M":
        T_floor_middle = se3.compose(se3.inverse(T_world_floor), T_world_middle)
        return T_middle_left.to(T_world_left.dtype).expand_as(T_world_left), se3.inverse(
            T_floor_middle
        )
    if frame == "F":
        return T_floor_left, T_floor_left
    raise ValueError(f"frame: expected 'L', 'M' or 'F', got {frame!r}")


@register(RefinerConfig, "refiner")
class Refiner(PoseModel):
    """MLP refinement of ``initial_cam`` in the frame of :class:`RefinerConfig` (see module doc).

    Outputs of ``forward``: ``joints_frame (B, J, 3)`` refined joints in the frame,
    ``initial_frame (B, J, 3)`` its input, ``T_frame_L (B, 4, 4)``.
    """

    inputs: ClassVar[frozenset[str]] = frozenset(
        {"initial_cam", "T_world_middle_tracked", "T_middle_cam"}
    )

    def __init__(self, config: RefinerConfig | None = None) -> None:
        super().__init__()
        cfg = config or RefinerConfig()
        if cfg.frame not in ("L", "M", "F"):
            raise ValueError(f"frame: expected 'L', 'M' or 'F', got {cfg.frame!r}")
        if cfg.loss not in ("mse", "l2"):
            raise ValueError(f"loss: expected 'mse' or 'l2', got {cfg.loss!r}")
        if cfg.num_joints < 1 or any(h < 1 for h in cfg.hidden):
            raise ValueError(
                f"num_joints/hidden: expected positive sizes, got {cfg.num_joints}, {cfg.hidden}"
            )
        self.config = cfg
        n_in = 3 * cfg.num_joints + (12 if cfg.condition else 0)
        self.mlp = mlp(n_in, cfg.hidden, 3 * cfg.num_joints, cfg.dropout, zero_last=cfg.residual)

    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        self.check_batch(batch)
        cfg = self.config
        initial = last_frame(batch["initial_cam"], "initial_cam")  # (B, J, 3)
        if initial.shape[-2:] != (cfg.num_joints, 3):
            raise ValueError(
                f"initial_cam: expected shape (B, T, {cfg.num_joints}, 3), "
                f"got {tuple(batch['initial_cam'].shape)}"
            )
        dtype = mlp_dtype(self.mlp)
        T_wm = last_frame(batch["T_world_middle_tracked"], "T_world_middle_tracked").to(dtype)
        T_ml = batch["T_middle_cam"][:, LEFT].to(dtype)
        T_frame_L, T_cond = frame_from_left(cfg.frame, T_wm, T_ml, cfg.up, cfg.floor_height)
        x = se3.transform_points(T_frame_L, initial.to(dtype))
        feats = x.flatten(1)
        if cfg.condition:
            feats = torch.cat([feats, T_cond[:, :3, :].flatten(1)], 1)
        delta = self.mlp(feats).view_as(x)
        y = x + delta if cfg.residual else delta
        return {"joints_frame": y, "initial_frame": x, "T_frame_L": T_frame_L}

    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        target = se3.transform_points(
            out["T_frame_L"], target_left_cam(batch).to(out["joints_frame"].dtype)
        )
        return joints_loss(out["joints_frame"], target, self.config.loss)

    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        return se3.transform_points(se3.inverse(out["T_frame_L"]), out["joints_frame"])
