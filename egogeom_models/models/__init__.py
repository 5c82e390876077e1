"""Models of ``egogeom_models``; importing this package registers them (see ``registry``)."""

from egogeom_models.models.egoglass import EgoGlass, EgoGlassConfig, egoglass_config
from egogeom_models.models.egoposeformer import EgoPoseFormer, EgoPoseFormerConfig
from egogeom_models.models.egowholebody import EgoWholeBody, EgoWholeBodyConfig
from egogeom_models.models.frame_model.backbone import FrameBackbone, FrameBackboneConfig
from egogeom_models.models.frame_model.fusion import Fusion, FusionConfig
from egogeom_models.models.frame_model.stf import STF, STFConfig
from egogeom_models.models.frame_model.streaming import FRAME, FRAMEConfig, StreamingFRAME
from egogeom_models.models.mean_pose import MeanPose, MeanPoseConfig
from egogeom_models.models.refiner import Refiner, RefinerConfig
from egogeom_models.models.streaming_step import FrameStep, streaming_step
from egogeom_models.models.unrealego import UnrealEgo, UnrealEgoConfig, unrealego_config

__all__ = [
    "EgoPoseFormer",
    "EgoPoseFormerConfig",
    "EgoGlass",
    "EgoGlassConfig",
    "egoglass_config",
    "UnrealEgo",
    "UnrealEgoConfig",
    "unrealego_config",
    "EgoWholeBody",
    "EgoWholeBodyConfig",
    "Refiner",
    "RefinerConfig",
    "FrameBackbone",
    "FrameBackboneConfig",
    "Fusion",
    "FusionConfig",
    "MeanPose",
    "MeanPoseConfig",
    "STF",
    "STFConfig",
    "FRAME",
    "FRAMEConfig",
    "StreamingFRAME",
    "FrameStep",
    "streaming_step",
]
