"""Run configs to and from JSON-ready dicts (``config.json``, checkpoints, cache hashes).

The ``model`` entry carries the model's registry name
(:func:`egogeom_models.registry.config_to_dict`), so any registered model config round-trips:
``from_dict(to_dict(cfg)) == cfg``. The dicts are what
:func:`egogeom_models.cache_store.config_hash` hashes: their keys and values must not change for
a given config, or caches and checkpoints already written stop matching. That is why settings
added later are declared with :func:`egogeom_models.fields.added` and left out while they hold
their defaults.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from egogeom_models.config.schema import DataConfig, OptimConfig, TrainConfig
from egogeom_models.fields import stable_asdict
from egogeom_models.registry import config_from_dict, config_to_dict, dataclass_from_dict

__all__ = ["LOCATION_FIELDS", "learned_from", "without_weight_sources", "to_dict", "from_dict"]

#: :class:`DataConfig` fields that say where files live or how fast they are read, not what a
#: run learns from: a copied run folder or cache stays valid when only these differ.
LOCATION_FIELDS = ("cache_root", "num_workers", "image_cache_mb")


def _plain(v: Any) -> Any:
    """``v`` with paths as strings and tuples as lists, recursively (JSON-ready)."""
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def learned_from(body: dict[str, Any], keys: tuple[str, ...]) -> dict[str, Any]:
    """The entries ``keys`` of a :func:`to_dict` body (``None`` where absent), its ``data``
    without :data:`LOCATION_FIELDS` and its ``model`` without pretrained-weights sources: what
    identifies a run (resume) or a cache (its hash)."""
    picked = {k: body.get(k) for k in keys}
    data = picked.get("data")
    if isinstance(data, dict):
        picked["data"] = {k: v for k, v in data.items() if k not in LOCATION_FIELDS}
    if "model" in picked:
        picked["model"] = without_weight_sources(picked["model"])
    return picked


def without_weight_sources(v: Any) -> Any:
    """``v`` with the ``weights`` of every ``trunk`` dict in it (nested models included) set to
    ``None``. The source only says where a fresh run's starting weights were read (checkpoints
    hold the trained ones), so a moved or renamed file neither breaks a resume nor makes a cache
    stale; ``None`` rather than dropping the key keeps the hashes of configs without a source."""
    if isinstance(v, list):
        return [without_weight_sources(x) for x in v]
    if not isinstance(v, dict):
        return v
    out = {k: without_weight_sources(x) for k, x in v.items()}
    trunk = out.get("trunk")
    if isinstance(trunk, dict) and "weights" in trunk:
        out["trunk"] = {**trunk, "weights": None}
    return out


def to_dict(cfg: TrainConfig) -> dict[str, Any]:
    """JSON-ready dict of a run config; ``model`` carries its registry name (settings declared
    with :func:`egogeom_models.fields.added` only where they differ from their default)."""
    out = stable_asdict(cfg)
    out["model"] = _plain(config_to_dict(cfg.model))
    return _plain(out)


def from_dict(data: dict[str, Any]) -> TrainConfig:
    """Inverse of :func:`to_dict`."""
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
