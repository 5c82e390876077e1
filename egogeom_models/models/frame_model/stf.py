"""Stereo Temporal Fusion (STF, paper Sec. 4.3): a transformer over the aligned stereo history.

Input: the backbone's per-view predictions of the last ``T`` steps (``window = 20`` at 15 Hz in
the paper, i.e. every second frame of a 30 fps stream: ``DataConfig(window=20, undersample=2)``),
``initial_views (B, T, V=2, J, 3)`` in each step's camera frames (cross-training cached), and the
**tracked** device poses ``T_world_middle_tracked (B, T, 4, 4)`` with the rig ``T_middle_cam (B,
V, 4, 4)``. Every prediction is expressed in the floor frame F of the **latest** step
(:func:`egogeom.frames.align_to_latest_floor`; the device frame is M), flattened per step to ``V *
J * 3`` numbers, embedded (Linear -> width), given a positional encoding over the T steps and fed
to an encoder of ``layers`` post-norm layers (multi-head self-attention over time + ReLU
feed-forward). A linear read-out predicts, per step, a residual over the mean of the two views
(zero-initialised: an untrained STF returns the stereo average in F).

Paper configuration (the defaults): 8 layers, width 512, feed-forward 512, 32 heads, T = 20. With
J = 15 that is :func:`parameter_count` = 12,703,789 parameters (learned positional encoding).

Training predicts the whole window; inference keeps the last step. The loss is L2 "in world
coordinates". Which world (``target``):

* ``"tracked"`` (default): the ground-truth joints of each step's left camera (``joints_cam``)
  placed in the world by the **tracked** camera pose of that step, then in the latest F (the same
  transforms as the inputs). The rigid map from F to the tracked world does not change an L2
  loss, so this is the world-frame loss of the device's own world. It never feeds ground truth to
  the inputs, and it does not ask the model to undo tracking drift, an offset its inputs cannot
  reveal; predictions mapped back to L (:meth:`STF.predict_camera`) are what evaluation scores.
* ``"world"``: the outputs mapped to the world by the tracked ``T_world_F`` of the latest step and
  compared with the ground-truth ``joints_world``; the residual tracking error (drift) then enters
  the loss as label noise.

Warm-up (fewer than ``window`` steps, e.g. the start of a stream): ``padding="repeat"`` repeats
the oldest step (predictions and pose) in front, ``"mask"`` also pads but hides the padded steps
from attention. :class:`~egogeom_models.models.frame_model.streaming.StreamingFRAME` does exactly
the same.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, ClassVar, Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from egogeom import frames, se3
from egogeom_models.base import LEFT, PoseModel, joints_loss
from egogeom_models.fields import added
from egogeom_models.nn.precision import full_precision
from egogeom_models.registry import register

__all__ = [
    "STFConfig",
    "STF",
    "STFEncoderLayer",
    "align_history",
    "pad_window",
    "parameter_count",
]


@dataclasses.dataclass(frozen=True)
class STFConfig:
    """STF settings (defaults: the paper's).

    Attributes:
        num_joints: J; views: V (2, stereo).
        window: T, the past steps seen (20 at 15 Hz in the paper).
        dim: model width; ff: feed-forward width; heads: attention heads; layers: encoder layers.
        dropout: dropout in the encoder layers (0 in eval mode anyway).
        pos_encoding: ``"learned"`` (T x dim parameters), ``"sinusoidal"`` (fixed, the oldest
            step at position 0) or ``"sinusoidal_inverted"`` (fixed, the latest step at position
            0: the reference implementation's).
        readout: ``"residual"`` (a zero-initialised linear residual over the views' mean: an
            untrained STF returns the stereo average) or ``"linear"`` (the reference's plain
            linear read-out).
        padding: warm-up handling, ``"repeat"`` the oldest step or ``"mask"`` it out.
        target: ``"tracked"`` or ``"world"`` (see the module docstring).
        loss: ``"mse"`` or ``"l2"`` (mean distance, the reference's).
        up, floor_height, floor_offset: define F (:func:`egogeom.frames.floor_frame`;
            ``floor_offset`` is added to every height in F: the reference's -0.75 puts F's
            origin 0.75 m above the floor).
    """

    num_joints: int = 15
    views: int = 2
    window: int = 20
    dim: int = 512
    ff: int = 512
    heads: int = 32
    layers: int = 8
    dropout: float = 0.1
    pos_encoding: Literal["learned", "sinusoidal", "sinusoidal_inverted"] = "learned"
    readout: Literal["residual", "linear"] = added("residual")
    padding: Literal["repeat", "mask"] = "repeat"
    target: Literal["tracked", "world"] = "tracked"
    loss: Literal["mse", "l2"] = "mse"
    up: Literal["y", "z"] = "y"
    floor_height: float = 0.0
    floor_offset: float = added(0.0)


def parameter_count(cfg: STFConfig) -> int:
    """Closed-form parameter count of :class:`STF` for ``cfg`` (documents the paper's size)."""
    d, n_in, n_out = cfg.dim, cfg.views * cfg.num_joints * 3, cfg.num_joints * 3
    attn = 3 * d * d + 3 * d + d * d + d  # fused q/k/v projection + output projection
    ffn = d * cfg.ff + cfg.ff + cfg.ff * d + d
    norms = 2 * 2 * d
    pos = cfg.window * d if cfg.pos_encoding == "learned" else 0
    return n_in * d + d + pos + cfg.layers * (attn + ffn + norms) + d * n_out + n_out


def pad_window(x: Tensor, window: int) -> tuple[Tensor, Tensor]:
    """Left-pads ``x: (B, n, ...)`` to ``(B, window, ...)`` by repeating its oldest step.

    Returns the padded tensor and ``valid: (window,)`` bool (False on the padding). ``n`` must
    be in ``[1, window]`` (a static shape, checked in Python).
    """
    n = x.shape[1]
    if not 1 <= n <= window:
        raise ValueError(f"window: expected 1 <= T <= {window} steps, got T = {n}")
    idx = (torch.arange(window, device=x.device) - (window - n)).clamp_min(0)
    valid = torch.arange(window, device=x.device) >= window - n
    return x.index_select(1, idx), valid


def align_history(
    points_cam: Tensor,
    T_world_device: Tensor,
    T_device_cams: Tensor,
    up: str = "y",
    floor_height: float = 0.0,
    floor_offset: float = 0.0,
) -> frames.AlignedHistory:
    """The STF's input alignment: ``points_cam (B, T, V, J, 3)`` in each step's camera frames,
    tracked ``T_world_device (B, T, 4, 4)`` (the device frame is M), ``T_device_cams (B, V, 4,
    4)`` -> :class:`egogeom.frames.AlignedHistory` in the latest F (no host syncs)."""
    eye = torch.eye(4, dtype=T_world_device.dtype, device=T_world_device.device)
    return frames.align_to_latest_floor(
        points_cam,
        T_world_device,
        T_device_cams,
        T_device_middle=eye,
        up=up,
        floor_height=floor_height,
        offset=floor_offset,
        check=False,
    )


def _sinusoid(window: int, dim: int, inverted: bool = False) -> Tensor:
    """``(window, dim)``: sin / cos of ``position * 10000^(-2i / dim)`` on the even / odd
    columns; ``inverted`` numbers the positions from the latest step (``window - 1`` first)."""
    pos = torch.arange(window, dtype=torch.float64)[:, None]
    if inverted:
        pos = window - 1 - pos
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float64) * (-math.log(10000.0) / dim))
    pe = torch.zeros(window, dim, dtype=torch.float64)
    pe[:, 0::2] = torch.sin(pos * freq)
    pe[:, 1::2] = torch.cos(pos * freq)[:, : dim // 2]
    return pe.to(torch.get_default_dtype())


class STFEncoderLayer(nn.Module):
    """Post-norm transformer encoder layer (attention -> add & norm -> FFN -> add & norm).

    The parameter layout of ``nn.TransformerEncoderLayer``; written out on
    ``F.scaled_dot_product_attention`` so that masked attention and ``torch.export`` need no fast
    path or nested tensors.
    """

    def __init__(self, dim: int, heads: int, ff: int, dropout: float) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"heads: width {dim} is not divisible by {heads} heads")
        self.heads, self.dropout = heads, dropout
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.ff1, self.ff2 = nn.Linear(dim, ff), nn.Linear(ff, dim)
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor, attn_mask: Tensor | None = None) -> Tensor:
        """``x: (B, T, dim)``; ``attn_mask: (B, 1, 1, T)`` bool, True where a key may be seen."""
        B, T, D = x.shape
        q, k, v = self.qkv(x).view(B, T, 3, self.heads, D // self.heads).permute(2, 0, 3, 1, 4)
        p = self.dropout if self.training else 0.0
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask, dropout_p=p)
        x = self.norm1(x + self.drop(self.proj(a.transpose(1, 2).reshape(B, T, D))))
        return self.norm2(x + self.drop(self.ff2(self.drop(F.relu(self.ff1(x))))))


@register(STFConfig, "stf")
class STF(PoseModel):
    """See the module docstring.

    ``forward`` returns ``joints_floor (B, T, J, 3)`` (every real step, in the latest F),
    ``inputs_floor (B, T, V, J, 3)`` (the aligned inputs), ``T_floor_cam (B, T, V, 4, 4)`` and
    ``T_world_floor (B, 4, 4)``. ``predict_camera`` maps the last step to the left camera.
    """

    inputs: ClassVar[frozenset[str]] = frozenset(
        {"initial_views", "T_world_middle_tracked", "T_middle_cam"}
    )
    targets: ClassVar[frozenset[str]] = frozenset({"joints_cam", "joints_world"})
    amp_safe: ClassVar[bool] = True  # geometry in full precision (nn.precision)

    def __init__(self, config: STFConfig | None = None) -> None:
        super().__init__()
        cfg = config or STFConfig()
        for n in ("num_joints", "views", "window", "dim", "ff", "heads", "layers"):
            v = getattr(cfg, n)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{n}: expected a positive integer, got {v!r}")
        for n, allowed in (
            ("pos_encoding", ("learned", "sinusoidal", "sinusoidal_inverted")),
            ("readout", ("residual", "linear")),
            ("padding", ("repeat", "mask")),
            ("target", ("tracked", "world")),
            ("loss", ("mse", "l2")),
        ):
            if getattr(cfg, n) not in allowed:
                raise ValueError(f"{n}: expected one of {allowed}, got {getattr(cfg, n)!r}")
        self.config = cfg
        J, V = cfg.num_joints, cfg.views
        self.embed = nn.Linear(V * J * 3, cfg.dim)
        if cfg.pos_encoding == "learned":
            self.pos = nn.Parameter(torch.randn(cfg.window, cfg.dim) * 0.02)
        else:
            inverted = cfg.pos_encoding == "sinusoidal_inverted"
            pe = _sinusoid(cfg.window, cfg.dim, inverted)
            self.register_buffer("pos", pe, persistent=False)
        self.layers = nn.ModuleList(
            STFEncoderLayer(cfg.dim, cfg.heads, cfg.ff, cfg.dropout) for _ in range(cfg.layers)
        )
        self.readout = nn.Linear(cfg.dim, J * 3)
        if cfg.readout == "residual":
            nn.init.zeros_(self.readout.weight)
            nn.init.zeros_(self.readout.bias)

    # ------------------------------------------------------------------ tensor-level core
    def encode(self, points_floor: Tensor, valid: Tensor | None = None) -> Tensor:
        """``points_floor: (B, window, V, J, 3)`` aligned in the latest F (already padded),
        ``valid: (window,)`` or ``(B, window)`` bool (used with ``padding="mask"``) ->
        ``(B, window, J, 3)`` fused joints in F. No data-dependent control flow."""
        cfg = self.config
        B, T = points_floor.shape[:2]
        if points_floor.shape[1:] != (cfg.window, cfg.views, cfg.num_joints, 3):
            raise ValueError(
                f"points_floor: expected shape (B, {cfg.window}, {cfg.views}, {cfg.num_joints}, "
                f"3), got {tuple(points_floor.shape)}"
            )
        dtype = self.embed.weight.dtype
        x = points_floor.to(dtype)
        mask = None
        if cfg.padding == "mask" and valid is not None:
            keep = valid.expand(B, T)
            x = torch.where(keep[:, :, None, None, None], x, torch.zeros_like(x))
            mask = keep[:, None, None, :]
        h = self.embed(x.flatten(2)) + self.pos.to(dtype)
        for layer in self.layers:
            h = layer(h, mask)
        out = self.readout(h).view(B, T, cfg.num_joints, 3)
        return x.mean(2) + out if cfg.readout == "residual" else out

    # ------------------------------------------------------------------ PoseModel
    def forward(self, batch: Mapping[str, Any]) -> dict[str, Tensor]:
        self.check_batch(batch)
        cfg = self.config
        pts = batch["initial_views"]
        if pts.ndim != 5 or pts.shape[2:] != (cfg.views, cfg.num_joints, 3):
            raise ValueError(
                f"initial_views: expected shape (B, T, {cfg.views}, {cfg.num_joints}, 3), "
                f"got {tuple(pts.shape)}"
            )
        dtype = self.embed.weight.dtype
        T_wd = batch["T_world_middle_tracked"].to(dtype)
        T_dc = batch["T_middle_cam"].to(dtype)
        n = pts.shape[1]
        if T_wd.shape[:2] != pts.shape[:2]:
            raise ValueError(
                f"T_world_middle_tracked: expected shape {tuple(pts.shape[:2])} + (4, 4), "
                f"got {tuple(T_wd.shape)}"
            )
        with full_precision(pts.device):  # the geometry outside autocast (nn.precision)
            al = align_history(
                pts.to(dtype), T_wd, T_dc, cfg.up, cfg.floor_height, cfg.floor_offset
            )
        # Alignment depends only on the latest pose, so padding the aligned history equals
        # aligning a padded one (what the streaming ring buffer holds).
        padded, valid = pad_window(al.points, cfg.window)
        y = self.encode(padded, valid)[:, cfg.window - n :]
        return {
            "joints_floor": y,
            "inputs_floor": al.points,
            "T_floor_cam": al.T_floor_cam,
            "T_world_floor": al.T_world_floor,
        }

    def targets_floor(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        """``(B, T, J, 3)`` ground-truth left-camera joints of every step in the latest F through
        the tracked transforms (the ``"tracked"`` target; the last T steps of ``joints_cam``)."""
        gt = batch["joints_cam"]
        if gt.ndim != 5:
            raise ValueError(f"joints_cam: expected shape (B, T, V, J, 3), got {tuple(gt.shape)}")
        T_fl = out["T_floor_cam"][:, :, LEFT]
        n = T_fl.shape[1]  # the steps the outputs cover (the window's last ones)
        return se3.transform_points(T_fl, gt[:, -n:, LEFT].to(T_fl.dtype))

    def loss(
        self, batch: Mapping[str, Any], out: Mapping[str, Tensor]
    ) -> tuple[Tensor, dict[str, float]]:
        y = out["joints_floor"]
        if self.config.target == "tracked":
            return joints_loss(y, self.targets_floor(batch, out), self.config.loss)
        world = se3.transform_points(out["T_world_floor"][:, None], y)
        gt = batch["joints_world"][:, -y.shape[1] :].to(y.dtype)
        return joints_loss(world, gt, self.config.loss)

    def predict_camera(self, batch: Mapping[str, Any], out: Mapping[str, Tensor]) -> Tensor:
        T_lf = se3.inverse(out["T_floor_cam"][:, -1, LEFT])
        return se3.transform_points(T_lf, out["joints_floor"][:, -1])
