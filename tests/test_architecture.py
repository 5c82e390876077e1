"""The import rules of docs/architecture.md, read from the source (every import, also inside
functions): each layer imports only itself and the layers below it, the core never imports the
learners, and the rig-frame transforms live in the core only."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Layer of each part of the core, lowest first (docs/architecture.md, "Layers").
CORE_LAYERS: dict[str, int] = {
    "egogeom._checks": 0,
    "egogeom._numeric": 0,
    "egogeom.atomic": 0,
    "egogeom.cameras": 1,
    "egogeom.se3": 2,
    "egogeom.frames": 3,
    "egogeom.keypoints": 3,
    "egogeom.skeleton": 3,
    "egogeom.io": 4,
    "egogeom.metrics": 4,
    "egogeom.viz": 5,
    "egogeom.synth": 5,
    "egogeom.cli": 6,
}

#: Names of rig-frame transforms: defined in egogeom.frames, never in a model file.
FRAME_TRANSFORMS = {
    "floor_frame",
    "middle_frame",
    "T_frame_left",
    "frame_from_left",
    "frame_to_views",
    "tracked_left",
    "align_to_latest_floor",
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> list[str]:
    """Every module ``path`` imports (absolute names; relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
            out.append(base)
            # ``from egogeom import se3`` imports the submodule se3
            out += [f"{base}.{a.name}" for a in node.names if base in ("egogeom", "egogeom_models")]
    return out


def _layer(module: str) -> int | None:
    best = None
    for prefix, layer in CORE_LAYERS.items():
        if module == prefix or module.startswith(prefix + "."):
            best = layer
    return best


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", _files("egogeom"), ids=lambda p: _module_name(p))
def test_core_layers_import_only_downward(path):
    me = _module_name(path)
    if me == "egogeom":
        return  # the package facade re-exports the public API
    mine = _layer(me)
    assert mine is not None, f"{me}: not in the layer table of docs/architecture.md"
    for target in _imports(path):
        assert not target.startswith("egogeom_models"), f"{me} imports the learners ({target})"
        theirs = _layer(target)
        if theirs is None:
            continue  # third-party, or the facade ``egogeom`` itself
        assert theirs <= mine, f"{me} (layer {mine}) imports {target} (layer {theirs})"


def test_cameras_stand_alone():
    for path in _files("egogeom/cameras"):
        for target in _imports(path):
            if target.startswith("egogeom"):
                assert _layer(target) in (0, 1), f"{_module_name(path)} imports {target}"


@pytest.mark.parametrize("path", _files("egogeom_models"), ids=lambda p: _module_name(p))
def test_no_model_file_defines_a_frame_transform(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    defined = {
        n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
    }
    assert not defined & FRAME_TRANSFORMS, (
        f"{_module_name(path)} defines {defined & FRAME_TRANSFORMS}"
    )


def test_the_rules_see_violations(monkeypatch):
    # the checker itself: a core module importing a learner, and a model defining a transform
    bad = ROOT / "egogeom" / "metrics" / "_probe_bad.py"
    monkeypatch.setattr(Path, "read_text", lambda self: "from egogeom_models import base\n")
    assert _imports(bad) == ["egogeom_models", "egogeom_models.base"]
    monkeypatch.undo()
    tree = ast.parse("def floor_frame(T):\n    return T\n")
    names = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert names & FRAME_TRANSFORMS == {"floor_frame"}
    assert _layer("egogeom.io.reader") == 4 and _layer("egogeom.cameras.ucm") == 1
    assert _layer("numpy") is None
