"""Model registry: a config dataclass type names its model.

``build_model(cfg)`` constructs the :class:`~egogeom_models.base.PoseModel` registered for
``type(cfg)``; models register with the :func:`register` decorator. Configs round-trip through
plain dicts (checkpoints, JSON logs) with :func:`config_to_dict` / :func:`config_from_dict`, which
record the registered name under ``"model"``; :func:`config_types` lists the registered configs
(the ``model`` field of :class:`~egogeom_models.config.TrainConfig` is their union).

The built-in models are the modules of :mod:`egogeom_models.models`: every one is imported on
the first lookup, so a new model file registers itself with no other edit.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import pkgutil
import typing
from collections.abc import Callable
from typing import Any, TypeVar

from egogeom_models.base import PoseModel
from egogeom_models.fields import stable_asdict

__all__ = [
    "build_model",
    "config_from_dict",
    "config_to_dict",
    "config_types",
    "dataclass_from_dict",
    "model_names",
    "model_name",
    "model_config_type",
    "register",
]

M = TypeVar("M", bound=type[PoseModel])

_BY_CONFIG: dict[type, type[PoseModel]] = {}
_BY_NAME: dict[str, type] = {}


def register(config_type: type, name: str) -> Callable[[M], M]:
    """Class decorator: ``@register(RefinerConfig, "refiner") class Refiner(PoseModel)``."""
    if not dataclasses.is_dataclass(config_type):
        raise TypeError(f"register: config_type must be a dataclass, got {config_type!r}")

    def deco(cls: M) -> M:
        if not (isinstance(cls, type) and issubclass(cls, PoseModel)):
            raise TypeError(f"register: {cls!r} is not a PoseModel subclass")
        known = _BY_NAME.get(name)
        if known is not None and known is not config_type:
            raise ValueError(f"register: name {name!r} already used by {known.__name__}")
        _BY_CONFIG[config_type] = cls
        _BY_NAME[name] = config_type
        return cls

    return deco


@functools.cache
def _load_builtin() -> None:
    # Importing a model module runs its @register decorator. The model modules import this
    # module (for ``register``), so the package is imported here, on first use, not at the top.
    import egogeom_models.models as package

    for info in pkgutil.iter_modules(package.__path__):
        importlib.import_module(f"{package.__name__}.{info.name}")


def model_names() -> list[str]:
    """Registered model names, sorted."""
    _load_builtin()
    return sorted(_BY_NAME)


def config_types() -> tuple[type, ...]:
    """The registered config dataclasses, in the order of their sorted names."""
    _load_builtin()
    return tuple(_BY_NAME[n] for n in sorted(_BY_NAME))


def model_config_type(name: str) -> type:
    """The config dataclass registered under ``name``."""
    _load_builtin()
    if name not in _BY_NAME:
        raise ValueError(f"model: unknown name {name!r}; known: {sorted(_BY_NAME)}")
    return _BY_NAME[name]


def model_name(cfg: Any) -> str:
    """The registered name of a model config (``"egowholebody"``, ``"frame_backbone"``): what
    tables call the method."""
    _load_builtin()
    return _name_of(type(cfg))


def _name_of(config_type: type) -> str:
    for n, t in _BY_NAME.items():
        if t is config_type:
            return n
    raise TypeError(
        f"build_model: no model registered for config type {config_type.__name__}; "
        f"known: {sorted(t.__name__ for t in _BY_CONFIG)}"
    )


def build_model(cfg: Any) -> PoseModel:
    """The model registered for ``type(cfg)``, constructed as ``Model(cfg)``."""
    _load_builtin()
    cls = _BY_CONFIG.get(type(cfg))
    if cls is None:
        _name_of(type(cfg))  # raises the informative error
    assert cls is not None
    return cls(cfg)


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """``{"model": name, **fields}`` (nested dataclasses as dicts, tuples as lists; settings
    declared with :func:`added` only where they differ from their default)."""
    _load_builtin()
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        raise TypeError(f"config_to_dict: expected a dataclass instance, got {type(cfg).__name__}")
    return {"model": _name_of(type(cfg)), **stable_asdict(cfg)}


def dataclass_from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuilds dataclass ``cls`` from ``dataclasses.asdict`` output (nested dataclasses and
    tuples restored from their annotations; unknown keys refused)."""
    if not isinstance(data, dict):
        raise TypeError(f"{cls.__name__}: expected a dict, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown keys {unknown} (fields: {sorted(names)})")
    kwargs = {}
    for k, v in data.items():
        kwargs[k] = _coerce(hints.get(k), v)
    return cls(**kwargs)


def _coerce(tp: Any, v: Any) -> Any:
    if tp is None:
        return v
    if isinstance(tp, type) and dataclasses.is_dataclass(tp) and isinstance(v, dict):
        return dataclass_from_dict(tp, v)
    origin = typing.get_origin(tp)
    if origin is tuple and isinstance(v, list):
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], x) for x in v)
        return tuple(_coerce(a, x) for a, x in zip(args, v, strict=False)) if args else tuple(v)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        for a in typing.get_args(tp):
            if isinstance(a, type) and dataclasses.is_dataclass(a) and isinstance(v, dict):
                return dataclass_from_dict(a, v)
            if typing.get_origin(a) is tuple and isinstance(v, list):
                return _coerce(a, v)
    return v


def config_from_dict(data: dict[str, Any]) -> Any:
    """Inverse of :func:`config_to_dict`."""
    if not isinstance(data, dict) or "model" not in data:
        raise ValueError("config_from_dict: expected a dict with a 'model' key")
    body = {k: v for k, v in data.items() if k != "model"}
    return dataclass_from_dict(model_config_type(data["model"]), body)
