"""The baselines of Tab. "methods" (:func:`baseline_experiment`), one entry per method.

Every baseline trains on the stereo backbone's data (views left + right, images, the same image
size) with its optimizer and epoch budget
(:func:`~egogeom_models.config.presets.stereo.stereo_preset`), so the methods differ only in
the model. Their model sizes are the models' own presets
(:func:`~egogeom_models.models.egoglass.egoglass_config`, ...).

* :data:`TWO_STAGE` — heatmap, then lifting: two runs (``stage="heatmap"``, then
  ``stage="lifting"`` loading the first run's ``checkpoints/last.pt`` as ``heatmap_weights``):
  EgoGlass and UnrealEgo.
* :data:`ONE_STAGE` — one run: EgoPoseFormer-style (``frame="L"``, as the paper adapted it).

A new baseline is its model file (which registers its config) plus one entry here.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

from egogeom_models.config.presets.stereo import STEREO_PRESETS, STEREO_VIEWS, stereo_preset
from egogeom_models.config.schema import TrainConfig
from egogeom_models.models.egoglass import egoglass_config
from egogeom_models.models.egoposeformer import egoposeformer_config
from egogeom_models.models.unrealego import unrealego_config

__all__ = [
    "TWO_STAGE",
    "ONE_STAGE",
    "BASELINE_STAGES",
    "baseline_experiment",
    "cli_presets",
]

#: Heatmap -> lifting methods: name -> ``make(preset, stage=, heatmap_size=(W/4, H/4),
#: [heatmap_weights=])``, the model's config.
TWO_STAGE: dict[str, Callable[..., Any]] = {
    "egoglass": egoglass_config,
    "unrealego": unrealego_config,
}

#: One-run methods: name -> (``make(preset)``, the model's config; what the CLI says of it).
ONE_STAGE: dict[str, tuple[Callable[[str], Any], str]] = {
    "egoposeformer": (functools.partial(egoposeformer_config, frame="L"), "frame L"),
}

#: The training runs of the baselines, in order (a ``-lifting`` run needs its ``-heatmap`` run).
BASELINE_STAGES = (
    *(f"{m}-{s}" for m in TWO_STAGE for s in ("heatmap", "lifting")),
    *ONE_STAGE,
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
    for model, make in TWO_STAGE.items():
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
    for model, (make_one, _) in ONE_STAGE.items():
        cfgs[model] = dataclasses.replace(base, model=make_one(name), data=data, out=root / model)
    return cfgs


def cli_presets() -> dict[str, tuple[str, TrainConfig]]:
    """CLI name -> (description, config): ``<name>-<stage>`` for every preset and stage of
    :data:`BASELINE_STAGES`."""
    out: dict[str, tuple[str, TrainConfig]] = {}
    for name in STEREO_PRESETS:
        for stage, cfg in baseline_experiment(name).items():
            if stage in ONE_STAGE:
                what = f"{stage} ({ONE_STAGE[stage][1]})"
            else:
                model, step = stage.rsplit("-", 1)
                what = f"{model} (stage {step})"
            out[f"{name}-{stage}"] = (f"{name}: baseline {what}", cfg)
    return out
