"""Named run configs, one module per family: :mod:`.monocular` (first stage + refiner),
:mod:`.stereo` (FRAME), :mod:`.baselines` (Tab. "methods"), :mod:`.refiner_frames` (the
refiner-frame study); :func:`~.catalogue.train_presets` names them for the CLI."""

from egogeom_models.config.presets.baselines import (
    BASELINE_STAGES,
    ONE_STAGE,
    TWO_STAGE,
    baseline_experiment,
)
from egogeom_models.config.presets.catalogue import FAMILIES, train_presets
from egogeom_models.config.presets.monocular import PRESETS, experiment, preset
from egogeom_models.config.presets.refiner_frames import (
    REFINER_FRAMES_PRESETS,
    refiner_frames_preset,
)
from egogeom_models.config.presets.stereo import (
    STEREO_PRESETS,
    STEREO_VIEWS,
    STF_UNDERSAMPLE,
    STF_WINDOW,
    stereo_experiment,
    stereo_preset,
)

__all__ = [
    "BASELINE_STAGES",
    "ONE_STAGE",
    "TWO_STAGE",
    "baseline_experiment",
    "FAMILIES",
    "train_presets",
    "PRESETS",
    "experiment",
    "preset",
    "REFINER_FRAMES_PRESETS",
    "refiner_frames_preset",
    "STEREO_PRESETS",
    "STEREO_VIEWS",
    "STF_UNDERSAMPLE",
    "STF_WINDOW",
    "stereo_experiment",
    "stereo_preset",
]
