"""MLP refiner of a first-stage prediction in a chosen frame: L, M or F (paper Tab. "monocular").

The initial prediction ``initial_cam`` (the left camera's joints J x 3, cached by cross-training)
is rototranslated into the frame ``frame``:

* ``"L"``: the left camera itself (identity);
* ``"M"``: the rig's middle frame, ``T_M_L = T_middle_cam[left]`` (fixed rig extrinsics);
* ``"F"``: the floor frame of the **tracked** middle pose,
  ``T_F_L = inv(floor_frame(T_world_middle_tracked)) @ T_world_middle_tracked @ T_middle_cam[left]``
  (:func:`egogeom.frames.T_frame_left`); ground-truth poses are never read.

An MLP maps the flattened joints (plus, with ``condition=True``, 12 numbers of a relative pose) to
a residual: ``refined = initial + MLP(...)`` in that frame (the last layer starts at zero, so an
untrained refiner returns its input). The loss compares with the ground-truth left-camera joints
mapped by the same tracked transform, and the prediction maps back to L
(:class:`~egogeom_models.models.in_frame.InFrameModel`).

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

from egogeom import se3
from egogeom.frames import RigFrame, T_frame_left, check_rig_frame
from egogeom_models.base import LEFT, last_frame
from egogeom_models.models.in_frame import InFrameModel, tracked_rig
from egogeom_models.nn.mlp import mlp, mlp_dtype
from egogeom_models.nn.precision import full_precision
from egogeom_models.registry import register

__all__ = ["RefinerConfig", "Refiner"]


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

    frame: RigFrame = "F"
    condition: bool = False
    num_joints: int = 15
    hidden: tuple[int, ...] = (512, 512)
    dropout: float = 0.0
    residual: bool = True
    loss: Literal["mse", "l2"] = "mse"
    up: Literal["y", "z"] = "y"
    floor_height: float = 0.0


@register(RefinerConfig, "refiner")
class Refiner(InFrameModel):
    """MLP refinement of ``initial_cam`` in the frame of :class:`RefinerConfig` (see module doc).

    Outputs of ``forward``: ``joints_frame (B, J, 3)`` refined joints in the frame,
    ``initial_frame (B, J, 3)`` its input, ``T_frame_L (B, 4, 4)``.
    """

    inputs: ClassVar[frozenset[str]] = frozenset(
        {"initial_cam", "T_world_middle_tracked", "T_middle_cam"}
    )
    amp_safe: ClassVar[bool] = True  # geometry in full precision (nn.precision)

    def __init__(self, config: RefinerConfig | None = None) -> None:
        super().__init__()
        cfg = config or RefinerConfig()
        check_rig_frame("frame", cfg.frame)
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
        with full_precision(initial.device):  # the geometry outside autocast (nn.precision)
            T_wm, T_mc = tracked_rig(batch, dtype)
            T_frame_L, T_cond = T_frame_left(
                cfg.frame, T_wm, T_mc[:, LEFT], cfg.up, cfg.floor_height
            )
            x = se3.transform_points(T_frame_L, initial.to(dtype))
        feats = x.flatten(1)
        if cfg.condition:
            feats = torch.cat([feats, T_cond[:, :3, :].flatten(1)], 1)
        delta = self.mlp(feats).view_as(x).to(x.dtype)  # float32 under autocast too
        y = x + delta if cfg.residual else delta
        return {"joints_frame": y, "initial_frame": x, "T_frame_L": T_frame_L}
