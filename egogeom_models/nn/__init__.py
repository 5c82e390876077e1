"""Building blocks of the learners: ResNet trunk (and its pretrained weights), light FPN,
heatmap + depth head, FisheyeViT front end, the refiners' MLP."""

from egogeom_models.nn.fisheye_vit import (
    FisheyeViT,
    FisheyeViTConfig,
    FisheyeViTOutput,
    PatchGrid,
    sample_patches,
    tangent_patch_grid,
)
from egogeom_models.nn.fpn import FPNConfig, LightFPN
from egogeom_models.nn.heads import HeatmapDepthHead, HeatmapsDepths, SkipHeatmapDepthHead
from egogeom_models.nn.mlp import mlp
from egogeom_models.nn.precision import full_precision
from egogeom_models.nn.pretrained import PAPER_WEIGHTS, load_pretrained, load_state_dict_file
from egogeom_models.nn.trunk import ResNetTrunk, TrunkConfig

__all__ = [
    "FPNConfig",
    "LightFPN",
    "FisheyeViT",
    "FisheyeViTConfig",
    "FisheyeViTOutput",
    "PatchGrid",
    "sample_patches",
    "tangent_patch_grid",
    "full_precision",
    "HeatmapDepthHead",
    "SkipHeatmapDepthHead",
    "HeatmapsDepths",
    "ResNetTrunk",
    "TrunkConfig",
    "load_state_dict_file",
    "load_pretrained",
    "PAPER_WEIGHTS",
    "mlp",
]
