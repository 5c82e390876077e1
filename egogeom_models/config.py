"""Typed run configs (dataclasses parsed by ``tyro``) and the named presets ``tiny``, ``cpu`` and
``paper``.

A :class:`TrainConfig` trains one model: its ``model`` field is a model config owned by the model
(:class:`~egogeom_models.models.EgoWholeBodyConfig` for the monocular first stage,
:class:`~egogeom_models.models.RefinerConfig` for the refiner), plus :class:`DataConfig` and
:class:`OptimConfig`. An :class:`Experiment` pairs the two stages of the monocular ablation with
the fold count of cross-training caching.

Presets (paper Sec. 5 for ``paper``):

=========  =============================================  ====================================
preset     first stage (backbone)                         refiner
=========  =============================================  ====================================
paper      ResNet-50 trunk, 256 x 256, AdamW lr 3e-5,     MLP 512-512, AdamW lr 3e-4,
           wd 1e-5, 6 epochs, batch 16                    wd 1e-4, 2 epochs, batch 16
cpu        ResNet-18 trunk at width 16, 1 block per       the same MLP, lr 1e-3, 3 epochs,
           stage, 96 x 96, lr 1e-3 cosine, 6 epochs,      batch 64 (seconds on 2 cores)
           batch 16, photometric 0.5, channels-last,
           k = 2
tiny       width-8 ResNet-18 trunk, 64 x 48, 2 epochs     MLP 64-64, 3 epochs (tests, CI)
=========  =============================================  ====================================

The ``cpu`` and ``tiny`` learning rates are larger than the paper's: their trunks start from
random weights (no download), not ImageNet. The ``cpu`` first stage was chosen on validation
actors (never test actors) of a 48-actor, 96 px synthetic set (44 training actors, 4 validation
actors, mean pose 354 mm): after 4 epochs the plain preset gave 241 mm, a cosine schedule 246,
photometric augmentation with a x2 upsampling head 244; after one epoch, two more blocks at
stride 16 with a 128-channel head gave 272 against 273 (stopped there) and a 2D term
(``uv_weight=1``) 314 (stopped). Recipes barely move it; the number of training actors does
(examples/learning_curve.py). So the preset spends its time on data (60 actors), keeps the
cheap trunk, and takes the cosine schedule and the augmentation for the longer run. The
refiner's 3 epochs give about the optimizer steps its earlier 10 epochs had on a 3x smaller
cache.

A :class:`StereoExperiment` holds FRAME's three stages (paper Sec. 4-5): the stereo backbone
(:class:`~egogeom_models.models.FrameBackboneConfig`, both views, cross-training cache
``frame_backbone`` of both views' predictions), the single-frame fusion of the ablation rows
(:class:`~egogeom_models.models.FusionConfig`) and the STF
(:class:`~egogeom_models.models.STFConfig`) over ``window = 20`` steps at 15 Hz
(``undersample = 2`` on the 30 fps data):

=========  ==================================  ======================  ========================
preset     stereo backbone                     fusion (MLP)            STF
=========  ==================================  ======================  ========================
paper      ResNet-50, 256 x 256, lr 3e-5,      512-512, lr 3e-4,       8 layers, width 512,
           wd 1e-5, 6 epochs, batch 16         wd 1e-4, 2 epochs       ff 512, 32 heads, T = 20;
                                                                       lr 3e-4, wd 1e-4, 2 epochs
cpu        the monocular cpu trunk and head    the cpu refiner's       4 layers, width 128,
           (width 16, 96 x 96), 4 epochs       settings                ff 256, 8 heads, T = 20;
                                                                       lr 5e-4, 10 epochs
tiny       the monocular tiny trunk, 64 x 48   64-64, 3 epochs         1 layer, width 32, 4
                                                                       heads, T = 8 (tiny
                                                                       actions are 30 frames)
=========  ==================================  ======================  ========================

The stereo backbone's trunk, head width, optimizer and epochs equal the monocular first stage's
of the same preset, so the "w/o stereo" row and the stereo rows differ only in the views. The
``cpu`` STF settings are a CPU-sized guess (not tuned on any split).

The baselines of Tab. "methods" (:func:`baseline_experiment`) train on the stereo backbone's data
(views left + right, images, the same image size) with its optimizer and epoch budget:
EgoGlass and UnrealEgo in two runs (``stage="heatmap"``, then ``stage="lifting"`` loading the
first run's ``checkpoints/last.pt`` as ``heatmap_weights``), EgoPoseFormer-style in one run
(``frame="L"``, as the paper adapted it). Every method reads the same image size. Their model
sizes are the models' own presets (:func:`~egogeom_models.models.egoglass.egoglass_config`, ...).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from egogeom_models.models.egoglass import EgoGlassConfig, egoglass_config
from egogeom_models.models.egoposeformer import EgoPoseFormerConfig, egoposeformer_config
from egogeom_models.models.egowholebody import EgoWholeBodyConfig
from egogeom_models.models.frame_backbone import FrameBackboneConfig
from egogeom_models.models.fusion import FusionConfig
from egogeom_models.models.refiner import RefinerConfig
from egogeom_models.models.stf import STFConfig
from egogeom_models.models.streaming import FrameConfig
from egogeom_models.models.unrealego import UnrealEgoConfig, unrealego_config
from egogeom_models.nn.trunk import TrunkConfig

__all__ = [
    "DataConfig",
    "OptimConfig",
    "TrainConfig",
    "Experiment",
    "StereoExperiment",
    "ModelConfig",
    "PRESETS",
    "STEREO_PRESETS",
    "preset",
    "experiment",
    "stereo_experiment",
    "stereo_preset",
    "BASELINE_STAGES",
    "baseline_experiment",
    "train_presets",
    "to_dict",
    "from_dict",
]

ModelConfig = (
    EgoWholeBodyConfig
    | RefinerConfig
    | FrameBackboneConfig
    | FusionConfig
    | STFConfig
    | FrameConfig
    | EgoGlassConfig
    | UnrealEgoConfig
    | EgoPoseFormerConfig
)

#: The paper's STF history: T = 20 steps at 15 Hz, i.e. every second frame at 30 fps.
STF_WINDOW, STF_UNDERSAMPLE = 20, 2
STEREO_VIEWS = ("left", "right")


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
        image_cache_mb: decoded-frame cache per worker.
        num_workers: data loader workers.
        fps: frame rate of the frame indices (temporal metrics).
        cache_name: name of the cross-training cache (``actions/<action>/cache/<name>/``).
        cache_root: separate root for the cache (``None``: inside the dataset folder).
        photometric: strength in [0, 1] of the photometric augmentation of training images
            (:func:`egogeom_models.augment.photometric_augment`; 0: none). Evaluation and
            caching always read the images as stored.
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


@dataclass
class TrainConfig:
    """One training run.

    Attributes:
        model: the model's config (its type selects the model in the registry).
        data, optim: see :class:`DataConfig`, :class:`OptimConfig`.
        out: run folder (``config.json``, ``log.jsonl``, ``checkpoints/``, ``eval.json``).
        seed: seeds model init, data order and workers.
        device: ``"auto"``, ``"cpu"``, ``"cuda"``; under torchrun ``cuda:<LOCAL_RANK>``.
        resume: continue from ``out/checkpoints/last.pt`` when it exists.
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


# ------------------------------------------------------------------------------------ presets
def _paper() -> Experiment:
    data = DataConfig(image_size=(256, 256))
    backbone = TrainConfig(
        model=EgoWholeBodyConfig(trunk=TrunkConfig(arch="resnet50")),
        data=data,
        optim=OptimConfig(lr=3e-5, weight_decay=1e-5, epochs=6, batch_size=16),
        out=Path("runs/paper/backbone"),
        folds=3,
    )
    refiner = TrainConfig(
        model=RefinerConfig(hidden=(512, 512)),
        data=dataclasses.replace(data, image_size=None),
        optim=OptimConfig(lr=3e-4, weight_decay=1e-4, epochs=2, batch_size=16, eval_batch_size=256),
        out=Path("runs/paper/refiner"),
    )
    return Experiment(backbone, refiner)


def _cpu() -> Experiment:
    data = DataConfig(image_size=(96, 96), image_cache_mb=768.0)
    backbone = TrainConfig(
        model=EgoWholeBodyConfig(
            trunk=TrunkConfig(arch="resnet18", width=16, blocks=(1, 1, 1)), head_hidden=64
        ),
        data=dataclasses.replace(data, photometric=0.5),
        optim=OptimConfig(
            lr=1e-3,
            weight_decay=1e-5,
            epochs=6,
            batch_size=16,
            eval_batch_size=64,
            schedule="cosine",
        ),
        out=Path("runs/cpu/backbone"),
        device="cpu",
        folds=2,
        num_threads=1,
        channels_last=True,
    )
    refiner = TrainConfig(
        model=RefinerConfig(hidden=(512, 512)),
        data=dataclasses.replace(data, image_size=None),
        optim=OptimConfig(lr=1e-3, weight_decay=1e-4, epochs=3, batch_size=64, eval_batch_size=512),
        out=Path("runs/cpu/refiner"),
        device="cpu",
        log_every=50,
        num_threads=1,
    )
    return Experiment(backbone, refiner)


def _tiny() -> Experiment:
    data = DataConfig(image_size=(64, 48))
    backbone = TrainConfig(
        model=EgoWholeBodyConfig(
            trunk=TrunkConfig(arch="resnet18", width=8, blocks=(1, 1, 1)), head_hidden=16
        ),
        data=data,
        optim=OptimConfig(lr=1e-3, weight_decay=1e-5, epochs=2, batch_size=4, eval_batch_size=16),
        out=Path("runs/tiny/backbone"),
        device="cpu",
        folds=2,
        log_every=1,
        progress=False,
        num_threads=1,
    )
    refiner = TrainConfig(
        model=RefinerConfig(hidden=(64, 64)),
        data=dataclasses.replace(data, image_size=None),
        optim=OptimConfig(lr=1e-3, weight_decay=1e-4, epochs=3, batch_size=8, eval_batch_size=64),
        out=Path("runs/tiny/refiner"),
        device="cpu",
        log_every=1,
        progress=False,
        num_threads=1,
    )
    return Experiment(backbone, refiner)


PRESETS = {"tiny": _tiny, "cpu": _cpu, "paper": _paper}


@dataclass
class StereoExperiment:
    """FRAME's stages: stereo backbone, single-frame fusion (ablation rows), STF."""

    backbone: TrainConfig
    fusion: TrainConfig
    stf: TrainConfig


def _stereo(name: str, stf: STFConfig, stf_optim: OptimConfig, window: int) -> StereoExperiment:
    """The stereo stages of preset ``name``: the monocular preset's backbone and refiner
    settings with both views, the fusion in place of the refiner, and the STF."""
    mono = PRESETS[name]()
    b, r = mono.backbone, mono.refiner
    assert isinstance(b.model, EgoWholeBodyConfig) and isinstance(r.model, RefinerConfig)
    bb = FrameBackboneConfig(
        num_joints=b.model.num_joints,
        trunk=b.model.trunk,
        head_hidden=b.model.head_hidden,
        head_upsample=b.model.head_upsample,
    )
    b_data = dataclasses.replace(b.data, views=STEREO_VIEWS, cache_name="frame_backbone")
    r_data = dataclasses.replace(r.data, views=STEREO_VIEWS, cache_name="frame_backbone")
    backbone = dataclasses.replace(
        b, model=bb, data=b_data, out=Path(f"runs/{name}/stereo_backbone")
    )
    fusion = dataclasses.replace(
        r,
        model=FusionConfig(num_joints=r.model.num_joints, hidden=r.model.hidden),
        data=r_data,
        out=Path(f"runs/{name}/fusion"),
    )
    stf_run = dataclasses.replace(
        r,
        model=stf,
        data=dataclasses.replace(r_data, window=window, undersample=STF_UNDERSAMPLE),
        optim=stf_optim,
        out=Path(f"runs/{name}/stf"),
    )
    return StereoExperiment(backbone, fusion, stf_run)


def _stereo_paper() -> StereoExperiment:
    optim = OptimConfig(lr=3e-4, weight_decay=1e-4, epochs=2, batch_size=16, eval_batch_size=256)
    return _stereo("paper", STFConfig(window=STF_WINDOW), optim, STF_WINDOW)


def _stereo_cpu() -> StereoExperiment:
    stf = STFConfig(window=STF_WINDOW, dim=128, ff=256, heads=8, layers=4)
    optim = OptimConfig(
        lr=5e-4, weight_decay=1e-4, epochs=10, batch_size=64, eval_batch_size=256, grad_clip=1.0
    )
    return _stereo("cpu", stf, optim, STF_WINDOW)


def _stereo_tiny() -> StereoExperiment:
    # Tiny actions have 30 frames: T = 20 at 15 Hz would span 39. T = 8 keeps the 15 Hz rate.
    stf = STFConfig(window=8, dim=32, ff=32, heads=4, layers=1)
    optim = OptimConfig(
        lr=1e-3, weight_decay=1e-4, epochs=3, batch_size=8, eval_batch_size=64, grad_clip=1.0
    )
    return _stereo("tiny", stf, optim, 8)


STEREO_PRESETS = {"tiny": _stereo_tiny, "cpu": _stereo_cpu, "paper": _stereo_paper}


def experiment(name: str) -> Experiment:
    """A fresh copy of the named experiment preset (``tiny``, ``cpu`` or ``paper``)."""
    if name not in PRESETS:
        raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {name!r}")
    return PRESETS[name]()


def preset(name: str, stage: Literal["backbone", "refiner"] = "backbone") -> TrainConfig:
    """The :class:`TrainConfig` of one stage of a preset."""
    if stage not in ("backbone", "refiner"):
        raise ValueError(f"stage: expected 'backbone' or 'refiner', got {stage!r}")
    return getattr(experiment(name), stage)


def stereo_experiment(name: str) -> StereoExperiment:
    """A fresh copy of the named FRAME (stereo) preset (``tiny``, ``cpu`` or ``paper``)."""
    if name not in STEREO_PRESETS:
        raise ValueError(f"preset: expected one of {sorted(STEREO_PRESETS)}, got {name!r}")
    return STEREO_PRESETS[name]()


def stereo_preset(
    name: str, stage: Literal["backbone", "fusion", "stf"] = "backbone"
) -> TrainConfig:
    """The :class:`TrainConfig` of one stage of a FRAME preset."""
    if stage not in ("backbone", "fusion", "stf"):
        raise ValueError(f"stage: expected 'backbone', 'fusion' or 'stf', got {stage!r}")
    return getattr(stereo_experiment(name), stage)


#: The training runs of the baselines, in order (a ``-lifting`` run needs its ``-heatmap`` run).
BASELINE_STAGES = (
    "egoglass-heatmap",
    "egoglass-lifting",
    "unrealego-heatmap",
    "unrealego-lifting",
    "egoposeformer",
)


def baseline_experiment(name: str, out: Path | None = None) -> dict[str, TrainConfig]:
    """The baselines' runs of preset ``name``, keyed by :data:`BASELINE_STAGES`.

    Every run takes the stereo backbone's data and optimizer (same views, image size, epochs,
    batch) so the methods differ only in the model. Run folders are ``out/<stage>`` (default
    ``runs/<name>``); each ``-lifting`` run loads ``<its -heatmap run>/checkpoints/last.pt``.
    """
    if name not in STEREO_PRESETS:
        raise ValueError(f"preset: expected one of {sorted(STEREO_PRESETS)}, got {name!r}")
    base = stereo_preset(name)
    root = Path("runs") / name if out is None else Path(out)
    W, H = base.data.image_size or (256, 256)
    # The heatmap models predict at stride 4: heatmap_size follows the images.
    size = {"heatmap_size": (W // 4, H // 4)}
    data = dataclasses.replace(base.data, views=STEREO_VIEWS, cache_name="baselines")
    cfgs: dict[str, TrainConfig] = {}
    for model, make in (("egoglass", egoglass_config), ("unrealego", unrealego_config)):
        hm_out = root / f"{model}-heatmap"
        cfgs[f"{model}-heatmap"] = dataclasses.replace(
            base, model=make(name, stage="heatmap", **size), data=data, out=hm_out
        )
        weights = str(hm_out / "checkpoints" / "last.pt")
        cfgs[f"{model}-lifting"] = dataclasses.replace(
            base,
            model=make(name, stage="lifting", heatmap_weights=weights, **size),
            data=data,
            out=root / f"{model}-lifting",
        )
    cfgs["egoposeformer"] = dataclasses.replace(
        base, model=egoposeformer_config(name, frame="L"), data=data, out=root / "egoposeformer"
    )
    return cfgs


def train_presets() -> dict[str, tuple[str, TrainConfig]]:
    """CLI presets: ``tiny``/``cpu``/``paper`` (first stage), ``<name>-refiner``, and FRAME's
    ``<name>-stereo`` (stereo backbone), ``<name>-fusion-refiner``, ``<name>-stf-refiner``
    (second stages on the ``frame_backbone`` cache; the ``-refiner`` suffix keeps them out of
    ``egogeom-models cache``), and the baselines' ``<name>-egoglass-heatmap``,
    ``<name>-egoglass-lifting``, ``<name>-unrealego-heatmap``, ``<name>-unrealego-lifting``,
    ``<name>-egoposeformer`` (see :func:`baseline_experiment`)."""
    out: dict[str, tuple[str, TrainConfig]] = {}
    for name in PRESETS:
        out[name] = (f"{name}: monocular first stage (EgoWholeBody-style)", preset(name))
    for name in PRESETS:
        out[f"{name}-refiner"] = (f"{name}: refiner on cached predictions", preset(name, "refiner"))
    for name in STEREO_PRESETS:
        out[f"{name}-stereo"] = (f"{name}: FRAME stereo backbone", stereo_preset(name))
    for name in STEREO_PRESETS:
        out[f"{name}-fusion-refiner"] = (
            f"{name}: FRAME single-frame stereo fusion on cached predictions",
            stereo_preset(name, "fusion"),
        )
        out[f"{name}-stf-refiner"] = (
            f"{name}: FRAME STF (T steps at 15 Hz) on cached predictions",
            stereo_preset(name, "stf"),
        )
    for name in STEREO_PRESETS:
        for stage, cfg in baseline_experiment(name).items():
            what = stage.replace("-", " (stage ") + ")" if "-" in stage else f"{stage} (frame L)"
            out[f"{name}-{stage}"] = (f"{name}: baseline {what}", cfg)
    return out


# ------------------------------------------------------------------------------ serialization
def _plain(v: Any) -> Any:
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


#: :class:`DataConfig` fields that say where files live or how fast they are read, not what a
#: run learns from: a copied run folder or cache stays valid when only these differ.
LOCATION_FIELDS = ("cache_root", "num_workers", "image_cache_mb")


def learned_from(body: dict[str, Any], keys: tuple[str, ...]) -> dict[str, Any]:
    """The entries ``keys`` of a :func:`to_dict` body (``None`` where absent), its ``data``
    without :data:`LOCATION_FIELDS`: what identifies a run (resume) or a cache (its hash)."""
    picked = {k: body.get(k) for k in keys}
    data = picked.get("data")
    if isinstance(data, dict):
        picked["data"] = {k: v for k, v in data.items() if k not in LOCATION_FIELDS}
    return picked


def to_dict(cfg: TrainConfig) -> dict[str, Any]:
    """JSON-ready dict of a run config; ``model`` carries its registry name."""
    from egogeom_models.registry import config_to_dict

    out = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
    out["model"] = _plain(config_to_dict(cfg.model))
    out["data"] = _plain(dataclasses.asdict(cfg.data))
    out["optim"] = _plain(dataclasses.asdict(cfg.optim))
    return _plain(out)


def from_dict(data: dict[str, Any]) -> TrainConfig:
    """Inverse of :func:`to_dict`."""
    from egogeom_models.registry import config_from_dict, dataclass_from_dict

    body = dict(data)
    model = config_from_dict(body.pop("model"))
    d = dataclass_from_dict(DataConfig, body.pop("data"))
    d = dataclasses.replace(
        d,
        root=Path(d.root),
        cache_root=None if d.cache_root is None else Path(d.cache_root),
        image_size=None if d.image_size is None else tuple(d.image_size),
    )
    o = dataclass_from_dict(OptimConfig, body.pop("optim"))
    cfg = dataclass_from_dict(TrainConfig, {**body, "model": None, "data": None, "optim": None})
    return dataclasses.replace(cfg, model=model, data=d, optim=o, out=Path(cfg.out))
