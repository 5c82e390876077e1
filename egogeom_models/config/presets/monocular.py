"""The monocular frame ablation's presets ``tiny``, ``cpu`` and ``paper`` (paper Sec. 5 for
``paper``): the first stage (EgoWholeBody-style) and the refiner on its cached predictions.

=========  =============================================  ====================================
preset     first stage (backbone)                         refiner
=========  =============================================  ====================================
paper      ResNet-50 trunk from timm's                    MLP 512-512, AdamW lr 3e-4,
           resnet50.fb_swsl_ig1b_ft_in1k, 256 x 256,      wd 1e-4, 2 epochs, batch 16
           AdamW lr 3e-5, wd 1e-5, 6 epochs, batch 16
cpu        ResNet-18 trunk at width 24, 1 block per       the same MLP, lr 1e-3, 3 epochs,
           stage, 96 x 96, stride-4 head with skips,      batch 64 (seconds on 2 cores)
           2D term + heatmap cross-entropy, pose
           branch, lr 2e-3 cosine, 3 epochs of left +
           mirrored right views, batch 16, photometric
           0.5, channel shuffle, cutout 0.5,
           channels-last, k = 2
tiny       width-8 ResNet-18 trunk, 64 x 48, 2 epochs     MLP 64-64, 3 epochs (tests, CI)
=========  =============================================  ====================================

The ``paper`` trunk starts from the FRAME reference's encoder (``PAPER_WEIGHTS``, read from the
Hugging Face cache or downloaded into it when a fresh run starts; docs/models.md, "Pretrained
weights").

The ``cpu`` and ``tiny`` learning rates are larger than the paper's: their trunks start from
random weights (no download), not ImageNet. The ``cpu`` first stage was chosen on validation
actors (never test actors) of a 48-actor, 96 px synthetic set (44 training actors, 4 validation
actors, mean pose 354 mm): after 4 epochs the plain preset gave 241 mm, a cosine schedule 246,
photometric augmentation with a x2 upsampling head 244; after one epoch, two more blocks at
stride 16 with a 128-channel head gave 272 against 273 (stopped there) and a 2D term
(``uv_weight=1``) 314 (stopped). Recipes barely move it; the number of training actors does
(examples/learning_curve.py). So the preset spends its time on data (54-60 actors), keeps the
cheap trunk, and takes the cosine schedule and the augmentation for the longer run. The
refiner's 3 epochs give about the optimizer steps its earlier 10 epochs had on a 3x smaller
cache. On the demo's own data (training actors 0-45, validation actors 46-52, mean pose 384 mm,
3,000 steps, docs/experiments/first_stage_loop.py) channel shuffling and cutout on top of the
photometric changes took the first stage from 320 to 301 mm (on the test actors the demo then
measured 258 against 257 mm without them: no gain there); a +-30 degree roll of the camera
(egogeom.cameras.rotate_view, exact for the fisheye) gave 327, a loss on the joint distance
instead of its square and a global regression branch did not help, and a stride-4 head with skip
connections and a cross-entropy term to Gaussian targets helped (about -15 mm) at twice the time
per step (not taken). Held-out actions of the training actors score 273 mm against 124 on the
trained frames: the gap is new poses as much as new looks. That pointed at the data. At about
the same number of rendered frames (stand-alone loop, validation actors, ratio to the mean
pose): 9 actions of 17 frames per actor instead of 3 of 50, 0.79 -> 0.71; plus the right views
mirrored (an exact flip for any lens, egogeom.io.mirror_item) and the pose branch, 0.69; plus
a cheaper stride-4 head (1x1 skips) with the cross-entropy term, 0.65 at 1.25x the time per
step; 18 actions of 9 frames with the mirrored views and the branch, 0.62 (docs/results.md,
"Motion diversity, mirrored views, the stride-4 head, the pose branch"). With that data the
first stage underfits rather than memorises (its error on training actors, 186 mm, is close to
the 209 mm on validation actors), and the same frames spread over 181 actors instead of 40 gave
the same 0.61: capacity and the learning rate pay now. On validation actors 40-46 lr 2e-3 took
the first stage from 209 to 200 mm (taken); width 32 to 195, both to 187 / 197 mm (two seeds),
but in the demo width 32 costs 1.47x the step (279 against 190 ms, two runs side by side) and
took it to 22.3 minutes, past its 20; at two epochs (the demo's time) width 32 gave 202 / 204 mm.
lr 4e-3, a 96-channel head and the 2D term at weight 6 did not help (docs/results.md, "Capacity
and the learning rate"). Cheaper steps (the augmentation as one colour matrix, memoized training
items, fused AdamW: 190 -> 128 ms a step side by side) then paid for width: on the same split
width 16 gave 204 mm, width 24 193 (185 ms a step) and width 32 191 (217 ms, past the demo's
20 minutes); 64 px images instead of 96 gave 210 (resolution is not the lever).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal

from egogeom_models.config.schema import DataConfig, Experiment, OptimConfig, TrainConfig
from egogeom_models.models.egowholebody import EgoWholeBodyConfig
from egogeom_models.models.refiner import RefinerConfig
from egogeom_models.nn.pretrained import PAPER_WEIGHTS
from egogeom_models.nn.trunk import TrunkConfig

__all__ = ["PRESETS", "experiment", "preset", "cli_presets"]


def reference_recipe(cfg: TrainConfig, workers: int = 0) -> TrainConfig:
    """``cfg`` trained the way the FRAME reference implementation trains (its Lightning
    trainer): 16-bit mixed precision, gradient norm clipped at 2.0, OneCycle over the run with a
    10 % warm-up (peak = ``cfg.optim.lr``), ``workers`` data-loader workers (the reference: 16)."""
    optim = dataclasses.replace(cfg.optim, grad_clip=2.0, schedule="onecycle", pct_start=0.1)
    data = dataclasses.replace(cfg.data, num_workers=workers) if workers else cfg.data
    return dataclasses.replace(cfg, precision="16-mixed", optim=optim, data=data)


#: Data-loader workers of the reference's image stages.
REFERENCE_WORKERS = 16


def _paper() -> Experiment:
    data = DataConfig(image_size=(256, 256))
    backbone = TrainConfig(
        model=EgoWholeBodyConfig(trunk=TrunkConfig(arch="resnet50", weights=PAPER_WEIGHTS)),
        data=data,
        optim=OptimConfig(lr=3e-5, weight_decay=1e-5, epochs=6, batch_size=16),
        out=Path("runs/paper/backbone"),
        folds=3,
    )
    backbone = reference_recipe(backbone, REFERENCE_WORKERS)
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
        # the 2D soft-argmax term (weight 3) and a x2 head (12 x 12 maps at 96 px): -30 mm on
        # validation actors at equal steps against the 3D loss alone (docs/results.md)
        # the stride-4 head with skips + the heatmap cross-entropy (weight 0.05) and the pose
        # branch: validation runs in docs/results.md ("Validation runs of the stand-alone loop")
        model=EgoWholeBodyConfig(
            # width 24: 204 -> 193 mm on validation actors (width 32: 191 at 1.2x its time)
            trunk=TrunkConfig(arch="resnet18", width=24, blocks=(1, 1, 1)),
            head_hidden=64,
            head_upsample=1,
            uv_weight=3.0,
            head_skips=True,
            heatmap_ce_weight=0.05,
            pose_branch=True,
        ),
        # channel shuffling and cutout: 320 -> 301 mm on validation actors (egogeom_models.augment);
        # the right views mirrored double the training items: 3 epochs = the former 6 in steps
        data=dataclasses.replace(
            data, photometric=0.5, channel_shuffle=1.0, cutout=0.5, mirror_right=True
        ),
        optim=OptimConfig(
            # 2e-3: 209 -> 200 mm on validation actors (the first stage underfits)
            lr=2e-3,
            weight_decay=1e-5,
            epochs=3,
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


#: Preset name -> a function returning a fresh :class:`Experiment`.
PRESETS = {"tiny": _tiny, "cpu": _cpu, "paper": _paper}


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


def cli_presets() -> dict[str, tuple[str, TrainConfig]]:
    """CLI name -> (description, config): ``<name>`` (first stage), then ``<name>-refiner``."""
    out: dict[str, tuple[str, TrainConfig]] = {}
    for name in PRESETS:
        out[name] = (f"{name}: monocular first stage (EgoWholeBody-style)", preset(name))
    for name in PRESETS:
        out[f"{name}-refiner"] = (f"{name}: refiner on cached predictions", preset(name, "refiner"))
    return out
