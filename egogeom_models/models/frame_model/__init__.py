"""The FRAME model: a stereo backbone, single-frame stereo fusion, the Stereo Temporal Fusion
(STF) in the floor frame of the latest step, and the streaming model that chains them.

* :mod:`~egogeom_models.models.frame_model.backbone`: :class:`FrameBackbone`, per-view 2.5D
  heatmaps and depths -> joints in each camera;
* :mod:`~egogeom_models.models.frame_model.fusion`: :class:`Fusion`, the single-frame rows of
  the stereo ablation;
* :mod:`~egogeom_models.models.frame_model.stf`: :class:`STF`, the temporal transformer;
* :mod:`~egogeom_models.models.frame_model.streaming`: :class:`FRAME` (backbone + STF, trained in
  two stages) and :class:`StreamingFRAME` (one frame in, one pose out).
"""

from egogeom_models.models.frame_model.backbone import FrameBackbone, FrameBackboneConfig
from egogeom_models.models.frame_model.fusion import (
    ABLATION_ROWS,
    AblationRow,
    Fusion,
    FusionConfig,
)
from egogeom_models.models.frame_model.stf import STF, STFConfig
from egogeom_models.models.frame_model.streaming import FRAME, FRAMEConfig, StreamingFRAME

__all__ = [
    "FrameBackbone",
    "FrameBackboneConfig",
    "Fusion",
    "FusionConfig",
    "AblationRow",
    "ABLATION_ROWS",
    "STF",
    "STFConfig",
    "FRAME",
    "FRAMEConfig",
    "StreamingFRAME",
]
