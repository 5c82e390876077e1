"""``egogeom-models``: train, cache and evaluate the learners from the command line (tyro).

Examples::

    egogeom-models train tiny --data.root data/toy --out runs/tiny      # first stage
    egogeom-models train cpu --data.root data/synth --resume             # continue a killed run
    egogeom-models cache cpu --data.root data/synth --folds 3            # cross-training caching
    egogeom-models train cpu-refiner --data.root data/synth --model.frame F
    egogeom-models evaluate --checkpoint runs/cpu/refiner/checkpoints/last.pt
    egogeom-models import framevision --backbone backbone.ckpt --stf stf.ckpt --out runs/frame \
        --data.root /data/frame --data.test-actors test_actor00 test_actor01
    torchrun --nproc_per_node 2 -m egogeom_models.cli train cpu --device cpu   # DDP (gloo)

Every field of :class:`~egogeom_models.config.TrainConfig` is a flag (``--optim.lr``,
``--data.test-actors actor08 actor09``, ...); ``<preset> --help`` lists them with the preset's
values. User errors print one line and exit 2 (``--debug``: the traceback).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import tyro

from egogeom.cli import report_user_errors
from egogeom_models.caching import cross_train_cache
from egogeom_models.config import DataConfig, TrainConfig, train_presets
from egogeom_models.data import split_sequences
from egogeom_models.distributed import cleanup, is_main
from egogeom_models.interop.framevision_run import import_framevision
from egogeom_models.models import EgoWholeBodyConfig, FrameBackboneConfig
from egogeom_models.registry import model_name
from egogeom_models.training.evaluate import evaluate_split, load_model
from egogeom_models.training.loop import train as run

__all__ = ["main"]

_PRESETS = train_presets()
if TYPE_CHECKING:
    PresetConfig = TrainConfig
    BackbonePreset = TrainConfig
else:
    PresetConfig = tyro.extras.subcommand_type_from_defaults(
        {k: v[1] for k, v in _PRESETS.items()}, {k: v[0] for k, v in _PRESETS.items()}
    )
    # Cross-training caching is for first stages whose predictions feed a second stage: the
    # monocular model and the stereo backbone (not refiners, not end-to-end baselines).
    _FIRST_STAGES = (EgoWholeBodyConfig, FrameBackboneConfig)
    _CACHEABLE = {k: v for k, v in _PRESETS.items() if isinstance(v[1].model, _FIRST_STAGES)}
    BackbonePreset = tyro.extras.subcommand_type_from_defaults(
        {k: v[1] for k, v in _CACHEABLE.items()}, {k: v[0] for k, v in _CACHEABLE.items()}
    )


def train(cfg: Annotated[PresetConfig, tyro.conf.arg(name="")]) -> None:
    """Train one model on the training split and evaluate it on the test actors."""
    _, _, test = split_sequences(cfg.data)
    try:
        res = run(cfg, eval_sequences=test or None)
        if is_main():
            print(
                f"trained {res.global_step} steps ({res.epoch} epochs) in {res.seconds:.1f} s; "
                f"checkpoint {res.checkpoint}"
            )
            if res.eval is not None:
                print(res.eval.table(model_name(cfg.model)))
    finally:
        cleanup()


def cache(cfg: Annotated[BackbonePreset, tyro.conf.arg(name="")]) -> None:
    """Cross-training caching: k folds by actor, each held-out fold predicted by a model that
    never saw it; the test actors by the final model trained on all training data."""
    try:
        rep = cross_train_cache(cfg, k=cfg.folds)
        if is_main():
            for run_name, seen in rep.trained_on.items():
                print(
                    f"{run_name}: trained on {len(seen)} sequences, wrote "
                    f"{len(rep.written.get(run_name, []))} caches"
                )
            print(f"final checkpoint: {rep.final_checkpoint}")
    finally:
        cleanup()


@dataclass
class EvaluateArgs:
    """Evaluate a checkpoint on a split of its own data config.

    Attributes:
        checkpoint: a ``.pt`` written by ``egogeom-models train``.
        split: ``test`` (the test actors), ``val`` or ``train``.
        device: ``cpu`` or ``cuda``.
        out: also write the full result as JSON here.
    """

    checkpoint: Path
    split: Literal["test", "val", "train"] = "test"
    device: str = "cpu"
    out: Path | None = None


def evaluate(args: Annotated[EvaluateArgs, tyro.conf.arg(name="")]) -> None:
    """Evaluate a checkpoint (MPJPE, PA-MPJPE, 3D-PCK, Jitter, NPP, MPE, FS)."""
    model, cfg = load_model(args.checkpoint, args.device)
    res = evaluate_split(model, cfg, args.split, device=args.device)
    print(res.table(model_name(cfg.model)))
    if args.out is not None:
        res.to_json(args.out)


@dataclass
class ImportArgs:
    """Import another project's trained model as a run folder (``evaluate``, ``egogeom view
    --run``, ``FRAME.streaming`` read it like any other run).

    Attributes:
        source: the project: ``framevision``, the FRAME reference implementation.
        backbone: its backbone checkpoint (Lightning ``.ckpt``).
        stf: its STF checkpoint (Lightning ``.ckpt``).
        out: the run folder to write (``config.json``, ``checkpoints/last.pt``, ``backbone/``,
            ``import.json``).
        data: the dataset the run is scored on (``--data.root``, ``--data.test-actors``,
            ``--data.image-size``); views, window and rate are the reference's.
        unprojection: ``fixed_point`` (the reference's five steps: its outputs exactly) or
            ``exact`` (the egogeom camera's inverse).
        overwrite: replace a run already in ``out``.
    """

    source: tyro.conf.Positional[Literal["framevision"]]
    backbone: Path
    stf: Path
    out: Path
    data: DataConfig = field(default_factory=lambda: DataConfig(image_size=(256, 256)))
    unprojection: Literal["fixed_point", "exact"] = "fixed_point"
    overwrite: bool = False


def import_(args: Annotated[ImportArgs, tyro.conf.arg(name="")]) -> None:
    """Import the FRAME reference's backbone and STF checkpoints as a run folder."""
    run = import_framevision(
        args.backbone,
        args.stf,
        args.out,
        args.data,
        unprojection=args.unprojection,
        overwrite=args.overwrite,
    )
    print(f"FRAME: {run.frame_checkpoint}")
    print(f"backbone: {run.backbone_checkpoint}")
    print(f"evaluate with: egogeom-models evaluate --checkpoint {run.frame_checkpoint}")


def _main(args: list[str]) -> int:
    tyro.extras.subcommand_cli_from_dict(
        {"train": train, "cache": cache, "evaluate": evaluate, "import": import_},
        prog="egogeom-models",
        description="Train, cache, evaluate and import the FRAME learners.",
        args=args,
        config=(tyro.conf.AvoidSubcommands,),
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``egogeom-models`` console script: user errors (``ValueError``,
    ``OSError``) print one line ``egogeom-models: error: ...`` and exit 2; ``--debug`` shows the
    traceback."""
    return report_user_errors("egogeom-models", sys.argv[1:] if argv is None else argv, _main)


if __name__ == "__main__":
    sys.exit(main())
