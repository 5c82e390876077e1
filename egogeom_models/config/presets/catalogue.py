"""The CLI's preset names: every family's ``cli_presets()``, in the order of :data:`FAMILIES`."""

from __future__ import annotations

from egogeom_models.config.presets import baselines, monocular, stereo
from egogeom_models.config.schema import TrainConfig

__all__ = ["FAMILIES", "train_presets"]

#: The preset families the CLI offers (the refiner-frame study's runs are the example's own).
FAMILIES = (monocular, stereo, baselines)


def train_presets() -> dict[str, tuple[str, TrainConfig]]:
    """CLI name -> (description, fresh config): ``tiny``/``cpu``/``paper`` (first stage),
    ``<name>-refiner``, FRAME's ``<name>-stereo`` (stereo backbone), ``<name>-fusion-refiner``,
    ``<name>-stf-refiner`` (second stages on the ``frame_backbone`` cache), and the baselines'
    ``<name>-egoglass-heatmap``, ``<name>-egoglass-lifting``, ``<name>-unrealego-heatmap``,
    ``<name>-unrealego-lifting``, ``<name>-egoposeformer`` (see
    :func:`~egogeom_models.config.presets.baselines.baseline_experiment`)."""
    out: dict[str, tuple[str, TrainConfig]] = {}
    for family in FAMILIES:
        entries = family.cli_presets()
        clash = sorted(set(entries) & set(out))
        if clash:
            raise ValueError(f"train_presets: {family.__name__} redefines {clash}")
        out.update(entries)
    return out
