"""Single-frame stereo fusion of the backbone's J_L, J_R: the rows of the paper's Tab. "ablations".

One module, three switches (:class:`FusionConfig`), on the backbone predictions of the window's
last frame ``initial_views (B, T, V=2, J, 3)`` (each view in its own camera frame, cached by
cross-training) and the **tracked** device pose:

* ``views``: ``"left"`` (J_L only, "w/o stereo") or ``"stereo"``;
* ``frame``: where the views are expressed and merged, and where the output lives:
  ``"LR"`` (no alignment: each view stays in its own camera frame, the output is in L),
  ``"L"``, ``"M"`` (fixed rig extrinsics) or ``"F"`` (floor frame of the tracked pose,
  :func:`egogeom.frames.T_frame_left`);
* ``merge``: ``"avg"`` (mean of the aligned views, no parameters), ``"mlp"`` (an MLP over the
  flattened views predicts a residual over the left view in the output frame) or ``"mlp_avg"``
  (the same MLP, residual over the average). The MLP's last layer starts at zero, so an untrained
  fusion is the plain left view or average.

``condition=True`` also feeds the 12 numbers of the relative pose of the other frame
(``T_L_F`` in L, ``T_M_F`` in M, ``T_F_L`` in F).

The loss compares, in the output frame, with the ground-truth left-camera joints mapped by the same
tracked transform; :meth:`Fusion.predict_camera` maps back to L. Ground-truth poses are never read.

Backbone-side switches of the table are :class:`~egogeom_models.models.frame_model.backbone.
FrameBackboneConfig` fields (``shared_head`` = SH, ``lsa`` = LSA), and CT is a training-protocol
switch, not a module: with CT the fusion trains on the cross-training cache (every prediction
from a backbone that never saw its sequence), without CT on the predictions of the final backbone
on its own training sequences (:data:`ABLATION_ROWS` lists every row as these switches).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, ClassVar, Literal, NamedTuple

import torch
from torch import Tensor, nn

from egogeom import se3
from egogeom.frames import RIG_FRAMES, T_frame_left
from egogeom_models.base import LEFT, last_frame
from egogeom_models.models.in_frame import InFrameModel, tracked_rig
from egogeom_models.nn.mlp import mlp, mlp_dtype
from egogeom_models.nn.precision import full_precision
from egogeom_models.registry import register

__all__ = ["FusionConfig", "Fusion", "AblationRow", "ABLATION_ROWS", "fusion_views"]

FusionFrame = Literal["LR", "L", "M", "F"]


@dataclasses.dataclass(frozen=True)
class FusionConfig:
    """Fusion settings (the paper's best single-frame row: stereo, ``mlp_avg``, ``F``).

    Attributes:
        views: ``"left"`` or ``"stereo"``.
        merge: ``"avg"``, ``"mlp"`` or ``"mlp_avg"``.
        frame: ``"LR"``, ``"L"``, ``"M"`` or ``"F"``.
        condition: also feed the 12 numbers of the other frame's relative pose.
        num_joints: J; hidden: MLP hidden widths; dropout: after each hidden activation.
        loss: ``"mse"`` or ``"l2"``; up, floor_height: define F.
    """

    views: Literal["left", "stereo"] = "stereo"
    merge: Literal["avg", "mlp", "mlp_avg"] = "mlp_avg"
    frame: FusionFrame = "F"
    condition: bool = False
    num_joints: int = 15
    hidden: tuple[int, ...] = (512, 512)
    dropout: float = 0.0
    loss: Literal["mse", "l2"] = "mse"
    up: Literal["y", "z"] = "y"
    floor_height: float = 0.0


class AblationRow(NamedTuple):
    """One row of Tab. "ablations" as switches: label, frame label, backbone overrides
    (:class:`FrameBackboneConfig` fields, or ``None`` for the left-only monocular backbone),
    fusion overrides (:class:`FusionConfig` fields, or ``None`` for the STF), CT, paper MPJPE."""

    label: str
    frame: str
    backbone: dict[str, Any] | None
    fusion: dict[str, Any] | None
    cross_training: bool
    paper_mpjpe_mm: float


#: The table's rows (``backbone=None``: the monocular EgoWholeBody first stage on the left image;
#: ``fusion=None``: the STF on the cross-training cache).
ABLATION_ROWS: tuple[AblationRow, ...] = (
    AblationRow("w/o stereo", "L", None, dict(views="left", merge="avg", frame="L"), False, 87.94),
    AblationRow(
        "w/ avg",
        "M",
        dict(shared_head=False, lsa=False),
        dict(merge="avg", frame="M"),
        False,
        84.31,
    ),
    AblationRow(
        "w/ MLP",
        "L+R",
        dict(shared_head=False, lsa=False),
        dict(merge="mlp", frame="LR"),
        False,
        82.19,
    ),
    AblationRow(
        "w/ MLP+avg",
        "M",
        dict(shared_head=False, lsa=False),
        dict(merge="mlp_avg", frame="M"),
        False,
        81.69,
    ),
    AblationRow(
        "w/ MLP+avg+SH",
        "M",
        dict(shared_head=True, lsa=False),
        dict(merge="mlp_avg", frame="M"),
        False,
        74.13,
    ),
    AblationRow(
        "w/ MLP+avg+SH+LSA",
        "M",
        dict(shared_head=True, lsa=True),
        dict(merge="mlp_avg", frame="M"),
        False,
        71.31,
    ),
    AblationRow(
        "w/ MLP+avg+SH+LSA",
        "F",
        dict(shared_head=True, lsa=True),
        dict(merge="mlp_avg", frame="F"),
        False,
        59.53,
    ),
    AblationRow(
        "w/ MLP+avg+SH+LSA+CT",
        "F",
        dict(shared_head=True, lsa=True),
        dict(merge="mlp_avg", frame="F"),
        True,
        54.08,
    ),
    AblationRow("Ours (STF)", "F", dict(shared_head=True, lsa=True), None, True, 47.53),
)


def _check(cfg: FusionConfig) -> None:
    for n, allowed in (
        ("views", ("left", "stereo")),
        ("merge", ("avg", "mlp", "mlp_avg")),
        ("frame", ("LR", *RIG_FRAMES)),
        ("loss", ("mse", "l2")),
    ):
        if getattr(cfg, n) not in allowed:
            raise ValueError(f"{n}: expected one of {allowed}, got {getattr(cfg, n)!r}")
    if cfg.frame == "LR" and (cfg.views != "stereo" or cfg.merge != "mlp"):
        raise ValueError(
            "frame 'LR' (unaligned views) needs views='stereo' and merge='mlp' "
            f"(got views={cfg.views!r}, merge={cfg.merge!r}): averaging unaligned views is "
            "meaningless"
        )
    if cfg.num_joints < 1 or any(h < 1 for h in cfg.hidden):
        raise ValueError(
            f"num_joints/hidden: expected positive sizes, got {cfg.num_joints}, {cfg.hidden}"
        )


def fusion_views(
    frame: FusionFrame,
    points_cam: Tensor,
    T_world_middle: Tensor,
    T_middle_cams: Tensor,
    up: str = "y",
    floor_height: float = 0.0,
) -> tuple[Tensor, Tensor, Tensor]:
    """The views in the fusion frame.

    Args:
        frame: ``"LR"``, ``"L"``, ``"M"`` or ``"F"``.
        points_cam: ``(B, V, J, 3)`` each view in its camera frame.
        T_world_middle: ``(B, 4, 4)`` tracked pose of M.
        T_middle_cams: ``(B, V, 4, 4)`` rig extrinsics (view 0 left).

    Returns:
        ``views (B, V, J, 3)`` (``"LR"``: unchanged), ``T_out_L (B, 4, 4)`` (output frame from L;
        L itself for ``"LR"``) and the conditioning pose ``(B, 4, 4)``.
    """
    out = "L" if frame == "LR" else frame
    T_ml = T_middle_cams[:, LEFT]
    T_out_L, T_cond = T_frame_left(out, T_world_middle, T_ml, up, floor_height)
    if frame == "LR":
        return points_cam, T_out_L, T_cond
    # T_out_cam = T_out_L @ T_L_M @ T_M_cam for every view.
    T_out_cams = se3.compose(T_out_L, se3.inverse(T_ml))[:, None] @ T_middle_cams
    return se3.transform_points(T_out_cams, points_cam), T_out_L, T_cond


@register(FusionConfig, "fusion")
class Fusion(InFrameModel):
    """See the module docstring. ``forward`` returns ``joints_frame (B, J, 3)`` in the output
    frame, ``views_frame (B, V', J, 3)`` the (aligned) inputs and ``T_frame_L (B, 4, 4)``."""

    inputs: ClassVar[frozenset[str]] = frozenset(
        {"initial_views", "T_world_middle_tracked", "T_middle_cam"}
    )
    amp_safe: ClassVar[bool] = True  # geometry in full precision (nn.precision)
    _anchor: Tensor  # buffer (registered in __init__)

    def __init__(self, config: FusionConfig | None = None) -> None:
        super().__init__()
        cfg = config or FusionConfig()
        _check(cfg)
        self.config = cfg
        n_views = 1 if cfg.views == "left" else 2
        self.mlp: nn.Sequential | None = None
        if cfg.merge != "avg":
            n_in = n_views * 3 * cfg.num_joints + (12 if cfg.condition else 0)
            self.mlp = mlp(n_in, cfg.hidden, 3 * cfg.num_joints, cfg.dropout, zero_last=True)
        # dtype anchor for the parameter-free variants (avg).
        self.register_buffer("_anchor", torch.zeros(()), persistent=False)

    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        self.check_batch(batch)
        cfg = self.config
        pts = last_frame(batch["initial_views"], "initial_views")  # (B, V, J, 3)
        n_views = (1, 2) if cfg.views == "left" else (2,)  # a left-only cache has V = 1
        if pts.ndim != 4 or pts.shape[1] not in n_views or pts.shape[2:] != (cfg.num_joints, 3):
            raise ValueError(
                f"initial_views: expected shape (B, T, {' or '.join(map(str, n_views))}, "
                f"{cfg.num_joints}, 3), "
                f"got {tuple(batch['initial_views'].shape)}"
            )
        dtype = mlp_dtype(self.mlp) if self.mlp is not None else self._anchor.dtype
        with full_precision(pts.device):  # the geometry outside autocast (nn.precision)
            T_wm, T_mc = tracked_rig(batch, dtype)
            views, T_frame_L, T_cond = fusion_views(
                cfg.frame, pts.to(dtype), T_wm, T_mc[:, : pts.shape[1]], cfg.up, cfg.floor_height
            )
        if cfg.views == "left":
            views = views[:, :1]
        base = views.mean(1) if cfg.merge != "mlp" else views[:, LEFT]
        y = base
        if self.mlp is not None:
            feats = views.flatten(1)
            if cfg.condition:
                feats = torch.cat([feats, T_cond[:, :3, :].flatten(1)], 1)
            y = base + self.mlp(feats).view_as(base)
        return {"joints_frame": y, "views_frame": views, "T_frame_L": T_frame_L}
