"""The run configs: dataclasses parsed by ``tyro`` and serialized by
:mod:`egogeom_models.config.serialize`.

A :class:`TrainConfig` trains one model: its ``model`` field is a model config owned by the model
(:class:`~egogeom_models.models.EgoWholeBodyConfig` for the monocular first stage,
:class:`~egogeom_models.models.RefinerConfig` for the refiner, ...), plus :class:`DataConfig` and
:class:`OptimConfig`. :data:`ModelConfig`, the type of that field, is the union of the config
types in :mod:`egogeom_models.registry`: registering a model is enough for a run to hold it. An
:class:`Experiment` pairs the two stages of the monocular ablation, a :class:`StereoExperiment`
holds FRAME's three stages; the named presets are :mod:`egogeom_models.config.presets`.
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeAlias

from egogeom_models.models.egowholebody import EgoWholeBodyConfig
from egogeom_models.registry import config_types

__all__ = [
    "ModelConfig",
    "DataConfig",
    "OptimConfig",
    "TrainConfig",
    "Experiment",
    "StereoExperiment",
]

if TYPE_CHECKING:
    ModelConfig: TypeAlias = Any
else:
    #: ``A | B | ...`` over every registered model config (what ``tyro`` parses ``model`` as).
    ModelConfig = functools.reduce(operator.or_, config_types())


@dataclass
class DataConfig:
    """Which data a run reads and how.

    Attributes:
        root: FRAME-layout dataset folder.
        test_actors: held-out actors (never trained on, never cached from a model that saw them).
        val_actors: training actors held out for per-epoch validation (default: none).
        window, undersample, stride: windows of :class:`egogeom.io.FrameDataset`.
        joints: joint selection (``"mo2cap2"``: the 15 evaluated joints).
        views: cameras loaded; view 0 must be the left camera.
        image_size: ``(W, H)`` images are resized to (the cameras follow).
        image_cache_mb: decoded-frame cache per worker; a training set read in the main process
            (``num_workers=0``) keeps its built items up to this budget instead.
        num_workers: data loader workers.
        fps: frame rate of the frame indices (temporal metrics).
        cache_name: name of the cross-training cache (``actions/<action>/cache/<name>/``).
        cache_root: separate root for the cache (``None``: inside the dataset folder).
        photometric: strength in [0, 1] of the photometric augmentation of training images
            (:func:`egogeom_models.augment.photometric_augment`; 0: none). Evaluation and
            caching always read the images as stored.
        channel_shuffle: probability that a training image's RGB channels are permuted
            (:func:`egogeom_models.augment.shuffle_channels`).
        cutout: probability that a training image gets one occluding rectangle
            (:func:`egogeom_models.augment.cutout`).
        mirror_right: (monocular first stages, ``views=("left",)``) also train on every right
            view mirrored left-right (:func:`egogeom.io.mirror_item`): what the left camera
            would see of the mirrored body, exact for any lens; doubles the training items (an
            epoch is twice as long). Evaluation and caching never see mirrored items.
    """

    root: Path = Path("data/synth")
    test_actors: tuple[str, ...] = ()
    val_actors: tuple[str, ...] = ()
    window: int = 1
    undersample: int = 1
    stride: int = 1
    joints: str = "mo2cap2"
    views: tuple[str, ...] = ("left",)
    image_size: tuple[int, int] | None = (256, 256)
    image_cache_mb: float = 0.0
    num_workers: int = 0
    fps: float = 30.0
    cache_name: str = "egowholebody"
    cache_root: Path | None = None
    photometric: float = 0.0
    channel_shuffle: float = 0.0
    cutout: float = 0.0
    mirror_right: bool = False


@dataclass
class OptimConfig:
    """AdamW and its schedule.

    Attributes:
        lr, weight_decay, betas: AdamW.
        epochs: passes over the training set.
        batch_size: global batch (split evenly over DDP ranks).
        eval_batch_size: batch for evaluation and caching (per process).
        grad_clip: max gradient norm (``None``: no clipping).
        schedule: ``"constant"`` or ``"cosine"`` (to 0 over the run), after ``warmup_steps``.
    """

    lr: float = 3e-5
    weight_decay: float = 1e-5
    betas: tuple[float, float] = (0.9, 0.999)
    epochs: int = 6
    batch_size: int = 16
    eval_batch_size: int = 64
    grad_clip: float | None = None
    schedule: Literal["constant", "cosine"] = "constant"
    warmup_steps: int = 0

    def __post_init__(self) -> None:
        for name in ("lr", "weight_decay"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"optim.{name}: expected a finite number >= 0, got {v!r}")
        if not self.lr > 0:
            raise ValueError(f"optim.lr: expected > 0, got {self.lr!r}")
        for name in ("epochs", "batch_size", "eval_batch_size"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"optim.{name}: expected an integer >= 1, got {v!r}")
        if not (isinstance(self.warmup_steps, int) and self.warmup_steps >= 0):
            raise ValueError(
                f"optim.warmup_steps: expected an integer >= 0, got {self.warmup_steps!r}"
            )
        if len(self.betas) != 2 or not all(0.0 <= b < 1.0 for b in self.betas):
            raise ValueError(f"optim.betas: expected two numbers in [0, 1), got {self.betas!r}")
        if self.grad_clip is not None and not (
            math.isfinite(self.grad_clip) and self.grad_clip > 0
        ):
            raise ValueError(
                f"optim.grad_clip: expected a finite number > 0, got {self.grad_clip!r}"
            )
        if self.schedule not in ("constant", "cosine"):
            raise ValueError(
                f"optim.schedule: expected 'constant' or 'cosine', got {self.schedule!r}"
            )


@dataclass
class TrainConfig:
    """One training run.

    Attributes:
        model: the model's config (its type selects the model in the registry).
        data, optim: see :class:`DataConfig`, :class:`OptimConfig`.
        out: run folder (``config.json``, ``log.jsonl``, ``checkpoints/``, ``eval.json``).
        seed: seeds model init, data order and workers.
        device: ``"auto"``, ``"cpu"``, ``"cuda"``; under torchrun ``cuda:<LOCAL_RANK>``.
        resume: continue from ``out/checkpoints/last.pt`` when it exists (or, when it does not
            load, from the newest ``epoch_NNN.pt`` that does).
        allow_changed_optim: on resume, accept optimizer or schedule settings that differ from
            the checkpoint's (they are otherwise part of the run's identity).
        max_steps: stop (with a checkpoint) after this many optimizer steps in total.
        checkpoint_every: also checkpoint every N steps (0: at epoch ends only).
        log_every: steps between JSONL loss records.
        eval_every: epochs between validations (when ``data.val_actors`` is set).
        progress: tqdm progress bars (rank 0).
        deterministic: deterministic cuDNN (exact resume on GPU; a little slower).
        folds: k of cross-training caching (``egogeom-models cache``).
        find_unused_parameters: passed to DistributedDataParallel.
        num_threads: torch intra-op threads during the run (``None``: torch's default). The CPU
            presets use 1: on a small shared machine (2 cores) one thread per process measured
            13x faster per step than two (0.07 vs 0.92 s, cpu preset, busy machine).
        channels_last: keep the model's 4-D weights in channels-last memory order (convolutions
            then run channels-last); measured 0.74-0.85x the step time of the cpu presets'
            first stage on one CPU thread. Numbers change only by float rounding.
    """

    model: ModelConfig = field(default_factory=EgoWholeBodyConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    out: Path = Path("runs/train")
    seed: int = 0
    device: str = "auto"
    resume: bool = False
    allow_changed_optim: bool = False
    max_steps: int | None = None
    checkpoint_every: int = 0
    log_every: int = 10
    eval_every: int = 1
    progress: bool = True
    deterministic: bool = True
    folds: int = 3
    find_unused_parameters: bool = False
    num_threads: int | None = None
    channels_last: bool = False


@dataclass
class Experiment:
    """The two stages of the monocular frame ablation."""

    backbone: TrainConfig
    refiner: TrainConfig


@dataclass
class StereoExperiment:
    """FRAME's stages: stereo backbone, single-frame fusion (ablation rows), STF."""

    backbone: TrainConfig
    fusion: TrainConfig
    stf: TrainConfig
