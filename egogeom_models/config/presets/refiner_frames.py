"""The runs of the refiner-frame study (``examples/refiner_frames.py``): the EgoPoseFormer-style
model trained from stereo images with its anchors in L, M or F, the same run for every frame.

=========  ============  ===================================================================
preset     images        optimizer
=========  ============  ===================================================================
paper      256 x 256     AdamW lr 1e-4, wd 1e-4, 6 epochs, batch 16
cpu        96 x 96       lr 1e-3, wd 1e-5, 4 epochs, batch 16 (random-init trunk, 2 cores)
tiny       64 x 64       lr 3e-3, wd 1e-5, 2 epochs, batch 8 (CI: ~22 steps per epoch)
=========  ============  ===================================================================

The model sizes are :func:`~egogeom_models.models.egoposeformer.egoposeformer_config`'s; image
sides are multiples of 4 (the FPN's output stride). The model's ``frame`` is ``"L"`` here; the
study swaps it per row, and points ``data.root``, ``data.test_actors`` and ``out`` at its own
dataset and folders.
"""

from __future__ import annotations

from pathlib import Path

from egogeom_models.config.presets.stereo import STEREO_VIEWS
from egogeom_models.config.schema import DataConfig, OptimConfig, TrainConfig
from egogeom_models.models.egoposeformer import egoposeformer_config

__all__ = ["REFINER_FRAMES_PRESETS", "refiner_frames_preset"]


def _optim(name: str) -> OptimConfig:
    if name == "tiny":
        return OptimConfig(lr=3e-3, weight_decay=1e-5, epochs=2, batch_size=8)
    if name == "cpu":  # a random-init trunk: a larger lr than the paper's, a few epochs
        return OptimConfig(lr=1e-3, weight_decay=1e-5, epochs=4, batch_size=16, eval_batch_size=64)
    return OptimConfig(lr=1e-4, weight_decay=1e-4, epochs=6, batch_size=16, eval_batch_size=64)


#: Preset name -> ``(W, H)`` of the images (the tiny data is 64 px).
_IMAGE_SIZE = {"tiny": (64, 64), "cpu": (96, 96), "paper": (256, 256)}
REFINER_FRAMES_PRESETS = tuple(_IMAGE_SIZE)


def refiner_frames_preset(name: str) -> TrainConfig:
    """The run of preset ``name`` (``tiny``, ``cpu`` or ``paper``), frame ``"L"``."""
    if name not in _IMAGE_SIZE:
        raise ValueError(f"preset: expected one of {sorted(_IMAGE_SIZE)}, got {name!r}")
    cpu, tiny = name != "paper", name == "tiny"
    data = DataConfig(
        views=STEREO_VIEWS,
        image_size=_IMAGE_SIZE[name],
        image_cache_mb=0.0 if tiny else 256.0,
    )
    return TrainConfig(
        model=egoposeformer_config(name),
        data=data,
        optim=_optim(name),
        out=Path(f"runs/{name}/refiner_frames"),
        device="cpu" if cpu else "auto",
        log_every=1 if tiny else 20,
        progress=not tiny,
        num_threads=1 if cpu else None,
    )
