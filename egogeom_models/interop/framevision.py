"""The FRAME reference implementation (``framevision``) as egogeom_models modules.

The reference publishes a backbone and an STF checkpoint (Lightning ``.ckpt``):
``hyper_parameters["hydra"]["model"]["network"]`` is the Hydra config of the network and
``state_dict`` its weights under ``network._orig_mod.`` (the network was ``torch.compile``d).
This module reads both **without importing framevision, Lightning or Hydra** (a checkpoint is
loaded with ``weights_only=True``; the only class it may name besides torch's is ``pathlib``'s
path) and returns the project's own modules set up as the reference's architecture:

* :func:`load_backbone` -> :class:`~egogeom_models.models.FrameBackbone` with the timm ResNet
  encoder as a :class:`~egogeom_models.nn.ResNetTrunk`, the head's hidden width ``2 C / 4``,
  ``decoder="framevision"`` (raw per-view temperatures, ``column / (w - 1)``, mean of depth map x
  raw heatmap, z-depths) and, by default, ``unprojection="fixed_point"`` (the reference's five
  fixed-point steps; ``"exact"`` uses the egogeom camera's inverse instead);
* :func:`load_stf` -> :class:`~egogeom_models.models.STF` with ``nn.TransformerEncoderLayer``'s
  feed-forward width, the inverted sinusoidal encoding, the linear read-out and the reference's
  floor frame (``align_z_to="x"``, ``y_offset``).

:func:`backbone_forward` and :func:`stf_forward` take and return the reference's tensors
(normalised images, ``K`` of a 1 x 1 image, OpenCV-fisheye ``d``, 4 x 4 matrices) and keys, so
they drop in where framevision's ``Backbone`` / ``STF`` were called.

Example (the released networks' configs, without their weights):
    >>> from egogeom_models.interop import framevision as fv
    >>> bb = fv.backbone_config(fv.BACKBONE_NETWORK)
    >>> bb.trunk.arch, bb.head_hidden, bb.decoder, bb.unprojection
    ('resnet50', 512, 'framevision', 'fixed_point')
    >>> stf = fv.stf_config(fv.STF_NETWORK)
    >>> stf.window, stf.ff, stf.floor_offset
    (20, 2048, -0.75)
"""

from __future__ import annotations

import dataclasses
import pathlib
import pickle
import re
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from egogeom import se3
from egogeom.cameras.kannala_brandt import KannalaBrandt
from egogeom_models.models.frame_model.backbone import VIEWS, FrameBackbone, FrameBackboneConfig
from egogeom_models.models.frame_model.decoder import Unprojection
from egogeom_models.models.frame_model.stf import STF, STFConfig, _sinusoid
from egogeom_models.models.frame_model.streaming import FRAMEConfig
from egogeom_models.nn.trunk import TrunkConfig

__all__ = [
    "ReferenceCheckpoint",
    "BACKBONE_NETWORK",
    "STF_NETWORK",
    "read_checkpoint",
    "backbone_config",
    "frame_config",
    "stf_config",
    "backbone_state_dict",
    "stf_state_dict",
    "load_backbone",
    "load_stf",
    "reference_cameras",
    "backbone_forward",
    "stf_forward",
]

BACKBONE_TARGET = "framevision.model.Backbone"
STF_TARGET = "framevision.model.STF"
#: ``nn.TransformerEncoderLayer``'s default feed-forward width (the reference does not set it).
TORCH_FEEDFORWARD = 2048
#: ``compute_relpose_to_floor``'s default ``y_offset``.
REFERENCE_Y_OFFSET = -0.75
_TRUNK_ARCHS = ("resnet18", "resnet34", "resnet50")


#: The reference's released backbone network (``configs/model/backbone.yaml``, 15 joints).
BACKBONE_NETWORK: dict[str, Any] = {
    "_target_": BACKBONE_TARGET,
    "num_keypoints": 15,
    "num_views": 2,
    "encoder": {
        "_target_": "framevision.model.encoders.FeatureExtractor",
        "name": "timm/resnet50.fb_swsl_ig1b_ft_in1k",
        "pretrained": True,
        "out_indices": [3],
        "num_views": 2,
    },
    "head_class": {
        "_target_": "framevision.model.heads.Fisheye25DHead",
        "_partial_": True,
        "num_keypoints": 15,
        "num_views": 2,
        "normalization": "none",
        "activation": "relu",
    },
}
#: The reference's released STF network (``configs/model/stf.yaml`` with T = 20).
STF_NETWORK: dict[str, Any] = {
    "_target_": STF_TARGET,
    "num_keypoints": 15,
    "time_steps": 20,
    "embed_dim": 512,
    "num_heads": 32,
    "num_layers": 8,
    "dropout": 0.1,
    "transform_kwargs": {"align_z_to": "x"},
}


@dataclasses.dataclass(frozen=True)
class ReferenceCheckpoint:
    """A framevision checkpoint's contents.

    Attributes:
        path: the file read.
        network: the Hydra config of the network (``_target_`` names its class).
        state_dict: the network's tensors, prefixes ``network.`` and ``_orig_mod.`` removed.
        hydra: the whole Hydra config stored with it (``{}`` when absent).
    """

    path: Path
    network: dict[str, Any]
    state_dict: dict[str, Tensor]
    hydra: dict[str, Any]


def read_checkpoint(path: str | Path) -> ReferenceCheckpoint:
    """Reads a framevision ``.ckpt`` as data (``torch.load(weights_only=True)``).

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not a framevision checkpoint, or holds objects that would run
            code to unpickle (named in the message).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"framevision: no checkpoint file {path}")
    try:
        with torch.serialization.safe_globals([pathlib.PosixPath, pathlib.PurePosixPath]):
            blob = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        lines = [ln for ln in str(err).splitlines() if "GLOBAL" in ln or "global" in ln]
        why = lines[0].strip() if lines else str(err).splitlines()[0][:200]
        raise ValueError(
            f"framevision: {path} cannot be read as data only (nothing is unpickled that would "
            f"run code): {why}"
        ) from err
    except (RuntimeError, EOFError, OSError) as err:
        raise ValueError(f"framevision: {path} is not a readable torch file ({err})") from err
    if not isinstance(blob, dict) or not isinstance(blob.get("state_dict"), dict):
        raise ValueError(f"framevision: {path} holds no 'state_dict' (not a Lightning checkpoint)")
    hparams = blob.get("hyper_parameters")
    hydra = hparams.get("hydra") if isinstance(hparams, dict) else None
    model = hydra.get("model") if isinstance(hydra, dict) else None
    network = model.get("network") if isinstance(model, dict) else None
    if not isinstance(network, dict) or not isinstance(network.get("_target_"), str):
        raise ValueError(
            f"framevision: {path} has no hyper_parameters['hydra']['model']['network'] config "
            "(was it written by framevision's train.py?)"
        )
    state: dict[str, Tensor] = {}
    for key, value in blob["state_dict"].items():
        if not key.startswith("network."):
            continue  # the loss and metric modules hold no weights of the network
        if not isinstance(value, Tensor):
            raise ValueError(f"framevision: {path}: state_dict[{key!r}] is not a tensor")
        state[key[len("network.") :].replace("_orig_mod.", "")] = value
    if not state:
        raise ValueError(f"framevision: {path}: no 'network.*' weights in its state_dict")
    return ReferenceCheckpoint(path, network, state, dict(hydra or {}))


# ---------------------------------------------------------------------------------- configs
def _expect(where: str, cfg: dict[str, Any], key: str, allowed: tuple[Any, ...]) -> None:
    if key in cfg and cfg[key] not in allowed:
        raise ValueError(f"framevision: {where}.{key} = {cfg[key]!r} is not supported ({allowed})")


def _no_extra(where: str, cfg: dict[str, Any], known: set[str]) -> None:
    extra = sorted(set(cfg) - known - {"_target_", "_partial_"})
    if extra:
        raise ValueError(f"framevision: {where} has settings egogeom does not model: {extra}")


def _trunk_config(encoder: dict[str, Any]) -> TrunkConfig:
    """timm ``FeatureExtractor`` config -> :class:`TrunkConfig` (ResNets cut after layer3)."""
    _no_extra(
        "encoder",
        encoder,
        {"name", "pretrained", "out_indices", "num_views", "layers", "channels", "stem_width"},
    )
    name = str(encoder.get("name", "resnet18"))
    arch = name.removeprefix("timm/").split(".")[0]
    if arch not in _TRUNK_ARCHS:
        raise ValueError(f"framevision: encoder {name!r}: only {_TRUNK_ARCHS} are supported")
    if list(encoder.get("out_indices") or []) != [3]:
        raise ValueError(
            f"framevision: encoder.out_indices = {encoder.get('out_indices')!r}: only [3] "
            "(stride 16, layer3) is supported"
        )
    channels = [int(c) for c in encoder.get("channels", [64, 128, 256, 512])]
    width = channels[0]
    if channels != [width, 2 * width, 4 * width, 8 * width]:
        raise ValueError(
            f"framevision: encoder channels {channels}: only stage widths (w, 2w, 4w, 8w) are "
            "supported"
        )
    layers = encoder.get("layers")
    blocks = None if layers is None else tuple(int(b) for b in list(layers)[:3])
    # timm's single 7x7 stem is 64 wide whatever stem_width says (that is for deep stems).
    stem = None if width == 64 else 64
    return TrunkConfig(arch=arch, width=width, blocks=blocks, stem_width=stem)  # type: ignore[arg-type]


def backbone_config(
    network: dict[str, Any], unprojection: Unprojection = "fixed_point"
) -> FrameBackboneConfig:
    """The Hydra config of ``framevision.model.Backbone`` -> :class:`FrameBackboneConfig`."""
    if network.get("_target_") != BACKBONE_TARGET:
        raise ValueError(f"framevision: not a backbone: _target_ {network.get('_target_')!r}")
    _no_extra("network", network, {"num_keypoints", "num_views", "encoder", "head_class"})
    if int(network.get("num_views", VIEWS)) != VIEWS:
        raise ValueError(f"framevision: num_views = {network['num_views']!r}: only 2 is supported")
    head = dict(network.get("head_class") or {})
    _no_extra(
        "head_class",
        head,
        {
            "num_keypoints",
            "num_views",
            "conv_hidden_factor",
            "activation",
            "normalization",
            "conv2d_kwargs",
            "softargmax_kwargs",
        },
    )
    _expect("head_class", head, "normalization", ("none",))
    _expect("head_class", head, "activation", ("relu",))
    _expect("head_class", head, "conv2d_kwargs", ({"kernel_size": 3, "padding": 1},))
    factors = list(head.get("conv_hidden_factor", [4]))
    if len(factors) != 1:
        raise ValueError(f"framevision: conv_hidden_factor = {factors}: one hidden layer only")
    trunk = _trunk_config(dict(network["encoder"]))
    stereo_channels = VIEWS * 4 * trunk.width * (4 if trunk.arch == "resnet50" else 1)
    beta = float(dict(head.get("softargmax_kwargs") or {}).get("beta", 10.0))
    return FrameBackboneConfig(
        num_joints=int(network["num_keypoints"]),
        trunk=trunk,
        head_hidden=stereo_channels // int(factors[0]),
        shared_head=True,
        init_beta=beta,
        depth_init=0.0,
        depth_kind="z",
        loss="l2",
        decoder="framevision",
        unprojection=unprojection,
    )


def stf_config(network: dict[str, Any]) -> STFConfig:
    """The Hydra config of ``framevision.model.STF`` -> :class:`STFConfig`."""
    if network.get("_target_") != STF_TARGET:
        raise ValueError(f"framevision: not an STF: _target_ {network.get('_target_')!r}")
    _no_extra(
        "network",
        network,
        {
            "num_keypoints",
            "time_steps",
            "num_views",
            "undersampling_factor",
            "transform_kwargs",
            "embed_dim",
            "num_heads",
            "num_layers",
            "dropout",
        },
    )
    tk = dict(network.get("transform_kwargs") or {})
    _no_extra("transform_kwargs", tk, {"align_z_to", "y_offset", "randomize"})
    _expect("transform_kwargs", tk, "align_z_to", ("x",))
    _expect("transform_kwargs", tk, "randomize", (False,))
    return STFConfig(
        num_joints=int(network["num_keypoints"]),
        views=int(network.get("num_views", VIEWS)),
        window=int(network["time_steps"]),
        dim=int(network.get("embed_dim", 512)),
        ff=TORCH_FEEDFORWARD,
        heads=int(network.get("num_heads", 8)),
        layers=int(network.get("num_layers", 4)),
        dropout=float(network.get("dropout", 0.1)),
        pos_encoding="sinusoidal_inverted",
        readout="linear",
        target="world",
        loss="l2",
        up="y",
        floor_height=0.0,
        floor_offset=float(tk.get("y_offset", REFERENCE_Y_OFFSET)),
    )


def frame_config(unprojection: Unprojection = "fixed_point") -> FRAMEConfig:
    """The released networks' architecture as a :class:`FRAMEConfig` (what
    ``egogeom-models import framevision`` builds from the released checkpoints)."""
    return FRAMEConfig(
        backbone=backbone_config(BACKBONE_NETWORK, unprojection), stf=stf_config(STF_NETWORK)
    )


# ---------------------------------------------------------------------------------- weights
_BACKBONE_KEYS = (
    (r"encoder\.model\.conv1\.", "trunk.stem.0."),
    (r"encoder\.model\.bn1\.", "trunk.stem.1."),
    (r"encoder\.model\.(layer[123])\.", r"trunk.\1."),
    (r"keypoint_predictor\.head\.0\.", "head.net.0."),
    (r"keypoint_predictor\.head\.3\.", "head.net.2."),
    (r"keypoint_predictor\.softargmax\.beta$", "soft_argmax.beta"),
)
_STF_KEYS = (
    (r"transformer\.embedding\.", "embed."),
    (r"transformer\.transformer_encoder\.layers\.(\d+)\.self_attn\.in_proj_", r"layers.\1.qkv."),
    (r"transformer\.transformer_encoder\.layers\.(\d+)\.self_attn\.out_proj\.", r"layers.\1.proj."),
    (r"transformer\.transformer_encoder\.layers\.(\d+)\.linear(\d)\.", r"layers.\1.ff\2."),
    (r"transformer\.transformer_encoder\.layers\.(\d+)\.(norm\d)\.", r"layers.\1.\2."),
    (r"transformer\.output_layer\.", "readout."),
)


def _rename(state: dict[str, Tensor], rules: tuple[tuple[str, str], ...]) -> dict[str, Tensor]:
    out: dict[str, Tensor] = {}
    for key, value in state.items():
        for pattern, repl in rules:
            new, n = re.subn("^" + pattern, repl, key)
            if n:
                out[new] = value
                break
        else:
            raise ValueError(f"framevision: unexpected weight {key!r} (not part of the model)")
    return out


def backbone_state_dict(state: dict[str, Tensor], config: FrameBackboneConfig) -> dict[str, Tensor]:
    """Reference backbone weights -> :class:`FrameBackbone` keys (the ``(1, V J, 1)``
    temperatures become ``(V, J)``)."""
    out = _rename(state, _BACKBONE_KEYS)
    beta = out.get("soft_argmax.beta")
    if beta is not None:
        if beta.numel() != VIEWS * config.num_joints:
            raise ValueError(
                f"framevision: softargmax.beta has {beta.numel()} temperatures, expected "
                f"{VIEWS} x {config.num_joints}"
            )
        out["soft_argmax.beta"] = beta.reshape(VIEWS, config.num_joints)
    return out


def stf_state_dict(state: dict[str, Tensor], config: STFConfig) -> dict[str, Tensor]:
    """Reference STF weights -> :class:`STF` keys. The fixed positional encoding is not a
    weight here: it is checked against egogeom's inverted sinusoid and dropped."""
    state = dict(state)
    pe = state.pop("transformer.positional_encoding.pos_enc", None)
    if pe is not None:
        mine = _sinusoid(config.window, config.dim, inverted=True).to(pe.dtype)
        if pe.shape[-2:] != mine.shape or not torch.allclose(
            pe.reshape(mine.shape), mine, atol=1e-5
        ):
            raise ValueError(
                "framevision: the checkpoint's positional encoding is not the inverted sinusoid "
                f"of {config.window} steps x {config.dim} (egogeom recomputes it)"
            )
    return _rename(state, _STF_KEYS)


def _load(model: torch.nn.Module, state: dict[str, Tensor], path: Path) -> None:
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise ValueError(
            f"framevision: {path} does not match the model its config describes (missing "
            f"{missing[:4]}, unexpected {unexpected[:4]})"
        )


def load_backbone(path: str | Path, unprojection: Unprojection = "fixed_point") -> FrameBackbone:
    """A framevision backbone checkpoint -> :class:`FrameBackbone` (eval mode, float32)."""
    ckpt = read_checkpoint(path)
    cfg = backbone_config(ckpt.network, unprojection)
    model = FrameBackbone(cfg)
    _load(model, backbone_state_dict(ckpt.state_dict, cfg), ckpt.path)
    return model.eval()


def load_stf(path: str | Path) -> STF:
    """A framevision STF checkpoint -> :class:`STF` (eval mode, float32)."""
    ckpt = read_checkpoint(path)
    cfg = stf_config(ckpt.network)
    model = STF(cfg)
    _load(model, stf_state_dict(ckpt.state_dict, cfg), ckpt.path)
    return model.eval()


# ---------------------------------------------------------------------------------- forwards
def reference_cameras(K: Tensor, d: Tensor, width: int, height: int) -> KannalaBrandt:
    """``K (..., 3, 3)`` of a 1 x 1 image and ``d (..., 4)`` -> egogeom cameras of
    ``width x height`` pixels (K's first row times W, its second times H)."""
    if K.shape[-2:] != (3, 3) or d.shape[-1:] != (4,):
        raise ValueError(
            f"K, d: expected (..., 3, 3) and (..., 4), got {tuple(K.shape)}, {tuple(d.shape)}"
        )
    if bool((K[..., 0, 1] != 0).any()):
        raise ValueError("K: the reference's unprojection ignores skew; egogeom needs K[0, 1] = 0")
    scale = K.new_tensor([width, height, 1.0])[:, None]
    return KannalaBrandt.from_K_d(K * scale, d.to(K.dtype), width, height)


def backbone_forward(
    model: FrameBackbone, images: Tensor, K: Tensor, d: Tensor
) -> dict[str, Tensor]:
    """framevision ``Backbone.forward`` on egogeom's :class:`FrameBackbone`.

    Args:
        images: ``(B, T, V, 3, H, W)`` ImageNet-normalised.
        K: ``(B, V, 3, 3)`` intrinsics normalised to a 1 x 1 image; d: ``(B, V, 4)`` OpenCV
            fisheye distortion.

    Returns:
        ``joints_3D_cc (B, T, V, J, 3)``, ``joints_2D_norm (B, T, V, J, 2)`` (in [0, 1]),
        ``heatmaps2D`` and ``depthmaps2D`` ``(B, T, V, J, h, w)`` (the latter is depth map x raw
        heatmap, as the reference returns it).
    """
    if images.ndim != 6 or images.shape[2] != VIEWS:
        raise ValueError(
            f"images: expected shape (B, T, {VIEWS}, 3, H, W), got {tuple(images.shape)}"
        )
    B, T = images.shape[:2]
    H, W = images.shape[-2:]
    dtype = next(model.parameters()).dtype
    cams = reference_cameras(K.to(dtype), d.to(dtype), int(W), int(H))
    heat, depth = model.maps(images.to(dtype).flatten(0, 1))
    heat, depth = heat.unflatten(0, (B, T)), depth.unflatten(0, (B, T))
    kp = model.decode(heat, depth, cams.unsqueeze(1))  # cameras (B, 1, V) against (B, T, V)
    size = kp.uv.new_tensor([float(W), float(H)])
    return {
        "joints_3D_cc": kp.points,
        "joints_2D_norm": kp.uv / size,
        "heatmaps2D": heat,
        "depthmaps2D": depth * heat,
    }


def stf_forward(
    model: STF,
    joints_3D_cc: Tensor,
    left2middle: Tensor,
    right2middle: Tensor,
    middle2world: Tensor,
) -> dict[str, Tensor]:
    """framevision ``STF.forward`` on egogeom's :class:`STF`.

    Args:
        joints_3D_cc: ``(B, T, V, J, 3)`` per-view joints in each step's camera.
        left2middle, right2middle: ``(B, 4, 4)`` the cameras in M; middle2world: ``(B, T, 4,
            4)`` the tracked device (M) poses.

    Returns:
        ``joints_3D (B, 1, J, 3)`` the latest step in the world, ``all_joints_3D (B, T, J, 3)``.
    """
    batch = {
        "initial_views": joints_3D_cc,
        "T_world_middle_tracked": middle2world,
        "T_middle_cam": torch.stack([left2middle, right2middle], 1),
    }
    out = model(batch)
    world = se3.transform_points(out["T_world_floor"][:, None], out["joints_floor"])
    return {"joints_3D": world[:, -1:], "all_joints_3D": world}
