"""The config package: every preset round-trips through its dict, the hashes that caches and
checkpoints already on disk are keyed by stay put, the model union is the registry's, the CLI
catalogue keeps its names, and no module of ``egogeom_models`` imports the project inside a
function (the old way around the training import circle)."""

from __future__ import annotations

import ast
import dataclasses
import sys
from pathlib import Path

import pytest

from egogeom_models.cache_store import config_hash
from egogeom_models.config import (
    PRESETS,
    REFINER_FRAMES_PRESETS,
    STEREO_PRESETS,
    ModelConfig,
    TrainConfig,
    baseline_experiment,
    experiment,
    from_dict,
    learned_from,
    preset,
    refiner_frames_preset,
    stereo_experiment,
    stereo_preset,
    to_dict,
    train_presets,
)
from egogeom_models.registry import config_types, model_names

ROOT = Path(__file__).resolve().parents[1]


def _every_preset() -> dict[str, TrainConfig]:
    cfgs = {k: cfg for k, (_, cfg) in train_presets().items()}
    for name in PRESETS:
        exp = experiment(name)
        cfgs |= {f"experiment/{name}/{s}": getattr(exp, s) for s in ("backbone", "refiner")}
    for name in STEREO_PRESETS:
        st = stereo_experiment(name)
        cfgs |= {f"stereo/{name}/{s}": getattr(st, s) for s in ("backbone", "fusion", "stf")}
        for stage, cfg in baseline_experiment(name, out=Path("/elsewhere")).items():
            cfgs[f"baseline/{name}/{stage}"] = cfg
    for name in REFINER_FRAMES_PRESETS:
        cfgs[f"refiner_frames/{name}"] = refiner_frames_preset(name)
    return cfgs


@pytest.mark.parametrize("key", sorted(_every_preset()))
def test_every_preset_round_trips_through_its_dict(key: str) -> None:
    cfg = _every_preset()[key]
    assert from_dict(to_dict(cfg)) == cfg


def _cache_hash(cfg: TrainConfig) -> str:
    # what cross_train_cache keys a cache by (its val_actors are cleared first)
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, val_actors=()))
    hashed = learned_from(to_dict(cfg), ("model", "data", "optim", "seed"))
    return config_hash({**hashed, "k": cfg.folds})


def test_pinned_hashes_of_the_cpu_presets() -> None:
    # A changed hash means caches and run folders of the earlier preset no longer resume: change
    # these only with the preset (last: width 24 of the cpu first stage).
    assert config_hash(to_dict(preset("cpu"))) == "ab623ea1f9dbe0d8"
    assert _cache_hash(preset("cpu")) == "0497bc053f72015b"
    assert _cache_hash(stereo_preset("cpu")) == "948edb9c01b15070"
    assert _cache_hash(preset("tiny")) == "ba9f8af2d3c3807d"


def test_presets_are_fresh_copies() -> None:
    a, b = preset("cpu"), preset("cpu")
    assert a == b and a is not b and a.data is not b.data
    with pytest.raises(ValueError, match="preset"):
        refiner_frames_preset("huge")


def test_model_union_is_the_registry() -> None:
    # every built-in model's config (tests may register more after the union was built)
    builtin = {t for t in config_types() if t.__module__.startswith("egogeom_models.models.")}
    assert set(ModelConfig.__args__) == builtin
    assert {"egowholebody", "mean_pose", "egoposeformer"} <= set(model_names())


def test_cli_catalogue_names_and_order() -> None:
    names = list(train_presets())
    mono = [*PRESETS, *(f"{n}-refiner" for n in PRESETS)]
    stereo = [f"{n}-stereo" for n in STEREO_PRESETS]
    stereo += [f"{n}-{s}-refiner" for n in STEREO_PRESETS for s in ("fusion", "stf")]
    stages = ("egoglass-heatmap", "egoglass-lifting", "unrealego-heatmap", "unrealego-lifting")
    base = [f"{n}-{s}" for n in STEREO_PRESETS for s in (*stages, "egoposeformer")]
    assert names == mono + stereo + base
    assert train_presets()["cpu-egoposeformer"][0] == "cpu: baseline egoposeformer (frame L)"
    assert train_presets()["tiny-unrealego-lifting"][0] == (
        "tiny: baseline unrealego (stage lifting)"
    )


def _function_local_project_imports(path: Path) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for inner in ast.walk(node):
            names = []
            if isinstance(inner, ast.ImportFrom) and inner.module:
                names = [inner.module]
            elif isinstance(inner, ast.Import):
                names = [a.name for a in inner.names]
            if any(n.split(".")[0] == "egogeom_models" for n in names):
                found.append(f"{path.relative_to(ROOT)}:{inner.lineno} in {node.name}")
    return found


def test_no_function_local_project_imports() -> None:
    # The one left: the registry loads the built-in models on first lookup (they import it).
    allowed = {"egogeom_models/registry.py"}
    found = [
        hit
        for p in sorted((ROOT / "egogeom_models").rglob("*.py"))
        if str(p.relative_to(ROOT)) not in allowed
        for hit in _function_local_project_imports(p)
    ]
    assert found == []


def test_prepare_refuses_a_preset_without_a_shared_dataset(tmp_path: Path) -> None:
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import _common as common
    finally:
        sys.path.remove(str(ROOT / "examples"))
    with pytest.raises(ValueError, match="no shared dataset"):
        common.prepare("gpu", tmp_path / "out", None, tmp_path / "data", 3, presets=("gpu",))
    with pytest.raises(ValueError, match="expected one of"):
        common.prepare("cpu", tmp_path / "out", None, tmp_path / "data", 3, presets=("gpu",))
