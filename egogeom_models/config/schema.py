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

from egogeom.metrics import METRICS
from egogeom_models.fields import added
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


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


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
        lr, weight_decay, betas: AdamW. Under ``schedule="onecycle"`` ``lr`` is the peak
            (``max_lr``) and, with ``cycle_momentum``, the schedule sets beta1 itself.
        epochs: passes over the training set.
        batch_size: global batch (split evenly over DDP ranks).
        eval_batch_size: batch for evaluation and caching (per process).
        grad_clip: max L2 norm of all gradients together (``None``: no clipping); under
            mixed precision the gradients are unscaled first. The norm (before clipping) is
            logged as ``grad_norm`` either way.
        schedule: stepped once per optimizer step. ``"constant"``; ``"cosine"`` (to 0 over
            the run), both after ``warmup_steps`` of linear warm-up; ``"onecycle"``: torch's
            ``OneCycleLR`` over the run's optimizer steps (``epochs`` x steps per epoch;
            ``max_steps`` does not shorten it): cosine warm-up from ``lr / div_factor`` to
            ``lr`` over the first ``pct_start`` of the steps, then cosine annealing to
            ``lr / (div_factor * final_div_factor)``.
        warmup_steps: linear warm-up steps of ``"constant"`` and ``"cosine"`` (``"onecycle"``
            warms up by itself: must be 0).
        pct_start, div_factor, final_div_factor: ``OneCycleLR``'s (torch's defaults 0.3, 25,
            1e4); ignored by the other schedules.
        cycle_momentum: ``"onecycle"`` also cycles AdamW's beta1 inversely to the lr, between
            torch's 0.85 (at the peak lr) and 0.95 (``betas[0]`` is then unused).
    """

    lr: float = 3e-5
    weight_decay: float = 1e-5
    betas: tuple[float, float] = (0.9, 0.999)
    epochs: int = 6
    batch_size: int = 16
    eval_batch_size: int = 64
    grad_clip: float | None = None
    schedule: Literal["constant", "cosine", "onecycle"] = "constant"
    warmup_steps: int = 0
    pct_start: float = added(0.3)
    div_factor: float = added(25.0)
    final_div_factor: float = added(1e4)
    cycle_momentum: bool = added(True)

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
        if self.schedule not in ("constant", "cosine", "onecycle"):
            raise ValueError(
                "optim.schedule: expected 'constant', 'cosine' or 'onecycle', "
                f"got {self.schedule!r}"
            )
        if not (_is_number(self.pct_start) and 0 < self.pct_start < 1):
            raise ValueError(
                f"optim.pct_start: expected a number in (0, 1), got {self.pct_start!r}"
            )
        for name in ("div_factor", "final_div_factor"):
            v = getattr(self, name)
            if not (_is_number(v) and v > 0):
                raise ValueError(f"optim.{name}: expected a finite number > 0, got {v!r}")
        if not isinstance(self.cycle_momentum, bool):
            raise ValueError(
                f"optim.cycle_momentum: expected true or false, got {self.cycle_momentum!r}"
            )
        if self.schedule == "onecycle" and self.warmup_steps:
            raise ValueError(
                f"optim.warmup_steps: {self.warmup_steps} with schedule 'onecycle', which warms "
                "up by itself (optim.pct_start); expected 0"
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
        allow_changed_optim: on resume, accept optimizer, schedule or ``precision`` settings
            that differ from the checkpoint's (they are otherwise part of the run's identity).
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
        precision: ``"32"`` (float32 throughout), ``"bf16-mixed"`` (the forward under
            ``torch.autocast`` in bfloat16) or ``"16-mixed"`` (autocast in float16 with a
            ``torch.amp.GradScaler``: scaled loss, gradients unscaled before clipping, steps
            with inf/NaN gradients skipped and the LR schedule held with them; the scaler's
            state is in the checkpoints). On the run's device, CUDA or CPU. The loss, the
            models' camera and rigid-transform geometry and the evaluation run in float32.
            Part of the run's identity on resume (like the optimizer settings).
        sync_batchnorm: under DDP on CUDA (world size > 1), convert the model's BatchNorm layers
            to ``nn.SyncBatchNorm`` (statistics over the global batch). Never on CPU / gloo,
            where SyncBatchNorm does not run; checkpoints keep the plain state-dict keys.
        tensorboard: also write every record of ``log.jsonl`` (losses, lr, grad norm,
            validation metrics) as TensorBoard scalars to ``<out>/tensorboard/`` (needs the
            ``tensorboard`` package: ``pip install 'egogeom[tensorboard]'``).
        best_metric: the validation metric (a key of :data:`egogeom.metrics.METRICS`) whose
            best value selects ``checkpoints/best.pt`` when ``data.val_actors`` is set; lower
            is better except for the percentages (3D-PCK, PCK-AUC, NPP).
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
    precision: Literal["32", "16-mixed", "bf16-mixed"] = added("32")
    sync_batchnorm: bool = added(True)
    tensorboard: bool = added(False)
    best_metric: str = added("MPJPE")

    def __post_init__(self) -> None:
        if self.precision not in ("32", "16-mixed", "bf16-mixed"):
            raise ValueError(
                f"precision: expected '32', '16-mixed' or 'bf16-mixed', got {self.precision!r}"
            )
        for name in ("sync_batchnorm", "tensorboard"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected true or false, got {getattr(self, name)!r}")
        if self.best_metric not in METRICS:
            raise ValueError(
                f"best_metric: expected one of {sorted(METRICS)}, got {self.best_metric!r}"
            )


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
