"""Typed run configs (dataclasses parsed by ``tyro``), their named presets and their dicts.

* :mod:`.schema` — :class:`TrainConfig` (one run: ``model``, :class:`DataConfig`,
  :class:`OptimConfig`, ...), :class:`Experiment`, :class:`StereoExperiment`; ``model`` is any
  config of :mod:`egogeom_models.registry` (:data:`ModelConfig`).
* :mod:`.presets` — ``tiny``, ``cpu`` and ``paper`` of every family (monocular, stereo,
  baselines, refiner frames) and :func:`train_presets`, the CLI's names.
* :mod:`.serialize` — :func:`to_dict` / :func:`from_dict` (``config.json``, checkpoints, cache
  hashes) and :func:`learned_from`.

Adding a model: its file in :mod:`egogeom_models.models` registers its config (then it
serializes and a run may hold it); a preset for it goes into the family's module of
:mod:`.presets` (for a baseline: one entry of :data:`~.presets.baselines.TWO_STAGE` or
:data:`~.presets.baselines.ONE_STAGE`).
"""

from egogeom_models.config.presets import (
    BASELINE_STAGES,
    PRESETS,
    REFINER_FRAMES_PRESETS,
    STEREO_PRESETS,
    STEREO_VIEWS,
    STF_UNDERSAMPLE,
    STF_WINDOW,
    baseline_experiment,
    experiment,
    preset,
    refiner_frames_preset,
    stereo_experiment,
    stereo_preset,
    train_presets,
)
from egogeom_models.config.schema import (
    DataConfig,
    Experiment,
    ModelConfig,
    OptimConfig,
    StereoExperiment,
    TrainConfig,
)
from egogeom_models.config.serialize import (
    LOCATION_FIELDS,
    from_dict,
    learned_from,
    to_dict,
)

__all__ = [
    "DataConfig",
    "OptimConfig",
    "TrainConfig",
    "Experiment",
    "StereoExperiment",
    "ModelConfig",
    "PRESETS",
    "STEREO_PRESETS",
    "STEREO_VIEWS",
    "STF_UNDERSAMPLE",
    "STF_WINDOW",
    "REFINER_FRAMES_PRESETS",
    "preset",
    "experiment",
    "stereo_experiment",
    "stereo_preset",
    "refiner_frames_preset",
    "BASELINE_STAGES",
    "baseline_experiment",
    "train_presets",
    "LOCATION_FIELDS",
    "learned_from",
    "to_dict",
    "from_dict",
]
