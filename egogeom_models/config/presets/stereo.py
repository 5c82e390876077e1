"""FRAME's presets ``tiny``, ``cpu`` and ``paper`` (paper Sec. 4-5): the stereo backbone
(:class:`~egogeom_models.models.FrameBackboneConfig`, both views, cross-training cache
``frame_backbone`` of both views' predictions), the single-frame fusion of the ablation rows
(:class:`~egogeom_models.models.FusionConfig`) and the STF
(:class:`~egogeom_models.models.STFConfig`) over ``window = 20`` steps at 15 Hz
(``undersample = 2`` on the 30 fps data):

=========  ==================================  ======================  ========================
preset     stereo backbone                     fusion (MLP)            STF
=========  ==================================  ======================  ========================
paper      the FRAME reference's: ResNet-50,   512-512, lr 3e-4,       the reference's: 8 layers,
           head 2048-512, its decoder, L2;     wd 1e-4, 2 epochs       width 512, ff 2048, 32
           256 x 256, lr 3e-5, wd 1e-5,                                heads, T = 20, inverted
           6 epochs, batch 16                                          sinusoid, linear read-out,
                                                                       L2 in the world; lr 3e-4,
                                                                       wd 1e-4, 4 epochs
cpu        the monocular cpu trunk and head    the cpu refiner's       4 layers, width 128,
           (width 24, 96 x 96), 4 epochs       settings                ff 256, 8 heads, T = 20;
                                                                       lr 5e-4, 10 epochs
tiny       the monocular tiny trunk, 64 x 48   64-64, 3 epochs         1 layer, width 32, 4
                                                                       heads, T = 8 (tiny
                                                                       actions are 30 frames)
=========  ==================================  ======================  ========================

The stereo backbone's trunk, head width, optimizer and epochs equal the monocular first stage's
of the same preset (:mod:`~egogeom_models.config.presets.monocular`), so the "w/o stereo" row and
the stereo rows differ only in the views, except in ``paper``, whose backbone and STF are the
reference implementation's architecture (parameter counts 18,257,562 and 25,288,749 with J = 15,
the reference's own) and recipe (16-bit mixed precision, gradient clip 2.0, OneCycle with a
10 % warm-up: :func:`~egogeom_models.config.presets.monocular.reference_recipe`);
``tests/test_interop_framevision.py`` holds both to the configs the reference stores in its
checkpoints. The
``cpu`` STF settings are a CPU-sized guess (not tuned on any split).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Literal

from egogeom_models.config.presets.monocular import experiment, reference_recipe
from egogeom_models.config.schema import OptimConfig, StereoExperiment, TrainConfig
from egogeom_models.models.egowholebody import EgoWholeBodyConfig
from egogeom_models.models.frame_model.backbone import FrameBackboneConfig
from egogeom_models.models.frame_model.fusion import FusionConfig
from egogeom_models.models.frame_model.stf import STFConfig
from egogeom_models.models.refiner import RefinerConfig

__all__ = [
    "STF_WINDOW",
    "STF_UNDERSAMPLE",
    "STEREO_VIEWS",
    "STEREO_PRESETS",
    "stereo_experiment",
    "stereo_preset",
    "cli_presets",
]

#: The paper's STF history: T = 20 steps at 15 Hz, i.e. every second frame at 30 fps.
STF_WINDOW, STF_UNDERSAMPLE = 20, 2
STEREO_VIEWS = ("left", "right")


def _stereo(
    name: str,
    stf: STFConfig,
    stf_optim: OptimConfig,
    window: int,
    **backbone_fields: Any,
) -> StereoExperiment:
    """The stereo stages of preset ``name``: the monocular preset's backbone and refiner
    settings with both views (``backbone_fields`` override :class:`FrameBackboneConfig`'s),
    the fusion in place of the refiner, and the STF."""
    mono = experiment(name)
    b, r = mono.backbone, mono.refiner
    assert isinstance(b.model, EgoWholeBodyConfig) and isinstance(r.model, RefinerConfig)
    fields: dict[str, Any] = {
        "num_joints": b.model.num_joints,
        "trunk": b.model.trunk,
        "head_hidden": b.model.head_hidden,
        "head_upsample": b.model.head_upsample,
    }
    bb = FrameBackboneConfig(**{**fields, **backbone_fields})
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


#: The FRAME reference implementation's STF (``configs/model/stf.yaml``): the feed-forward
#: width of ``nn.TransformerEncoderLayer``'s default, a fixed inverted sinusoid, a linear
#: read-out, the floor frame 0.75 m up, the L2 loss in the world.
PAPER_STF = STFConfig(
    window=STF_WINDOW,
    dim=512,
    ff=2048,
    heads=32,
    layers=8,
    dropout=0.1,
    pos_encoding="sinusoidal_inverted",
    readout="linear",
    target="world",
    loss="l2",
    floor_offset=-0.75,
)


def _paper() -> StereoExperiment:
    optim = OptimConfig(lr=3e-4, weight_decay=1e-4, epochs=4, batch_size=16, eval_batch_size=256)
    # The reference's head: hidden width = the stereo channels / 4 (2 x 1024 / 4), its decoder
    # (per-view temperatures from 10, corner-aligned soft-argmax, mean of depth map x raw
    # heatmap as a z-depth) and L2 loss; unprojected through the exact camera (identical to
    # its fixed-point steps below 90 degrees on the FRAME lens, and valid for every model).
    exp = _stereo(
        "paper",
        PAPER_STF,
        optim,
        STF_WINDOW,
        head_hidden=512,
        decoder="framevision",
        init_beta=10.0,
        depth_init=0.0,
        depth_kind="z",
        loss="l2",
    )
    exp.stf = reference_recipe(exp.stf)  # the backbone has it from the monocular preset
    return exp


def _cpu() -> StereoExperiment:
    stf = STFConfig(window=STF_WINDOW, dim=128, ff=256, heads=8, layers=4)
    optim = OptimConfig(
        lr=5e-4, weight_decay=1e-4, epochs=10, batch_size=64, eval_batch_size=256, grad_clip=1.0
    )
    return _stereo("cpu", stf, optim, STF_WINDOW)


def _tiny() -> StereoExperiment:
    # Tiny actions have 30 frames: T = 20 at 15 Hz would span 39. T = 8 keeps the 15 Hz rate.
    stf = STFConfig(window=8, dim=32, ff=32, heads=4, layers=1)
    optim = OptimConfig(
        lr=1e-3, weight_decay=1e-4, epochs=3, batch_size=8, eval_batch_size=64, grad_clip=1.0
    )
    return _stereo("tiny", stf, optim, 8)


#: Preset name -> a function returning a fresh :class:`StereoExperiment`.
STEREO_PRESETS = {"tiny": _tiny, "cpu": _cpu, "paper": _paper}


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


def cli_presets() -> dict[str, tuple[str, TrainConfig]]:
    """CLI name -> (description, config): ``<name>-stereo`` (stereo backbone), then per preset
    ``<name>-fusion-refiner`` and ``<name>-stf-refiner`` (second stages on the
    ``frame_backbone`` cache)."""
    out: dict[str, tuple[str, TrainConfig]] = {}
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
    return out
