"""Checkpoints that resume a run exactly and load with ``torch.load(weights_only=True)``.

A checkpoint holds the model, optimizer, scheduler and (under ``16-mixed``) GradScaler states,
the run's config as a JSON string,
package versions, the progress counters (epoch, batch within the epoch, global step) and the
RNG states of torch (CPU and CUDA), numpy and ``random`` as tensors — only tensors, strings and
numbers, so loading one never unpickles code. Files are written to a temp file in the same folder
and moved into place with ``os.replace``: a killed run leaves the previous checkpoint intact.
A file that does not load anyway (a disk fault, a copy cut short) raises :class:`CheckpointError`
naming it; :func:`newest_valid_checkpoint` then falls back to the newest ``epoch_NNN.pt``.
"""

from __future__ import annotations

import json
import pickle
import platform
import random
import re
import warnings
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from egogeom.atomic import atomic_path

__all__ = [
    "FORMAT",
    "CheckpointError",
    "newest_valid_checkpoint",
    "rng_state",
    "set_rng_state",
    "package_versions",
    "save_checkpoint",
    "load_checkpoint",
    "restore",
    "checkpoint_config",
]

FORMAT = "egogeom_models.checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read (truncated, garbage, another format)."""


def rng_state() -> dict[str, Any]:
    """RNG states of torch (CPU, every CUDA device), numpy's global generator and ``random``."""
    np_state = np.random.get_state()
    if not isinstance(np_state, tuple):  # the legacy form is a dict for non-MT19937 generators
        raise RuntimeError(
            "rng_state: numpy's global generator is not MT19937 "
            f"(got a {type(np_state).__name__} state)"
        )
    py_state = random.getstate()
    out: dict[str, Any] = {
        "torch": torch.get_rng_state(),
        "numpy_keys": torch.from_numpy(np.asarray(np_state[1], dtype=np.int64)),
        "numpy_pos": int(np_state[2]),
        "numpy_has_gauss": int(np_state[3]),
        "numpy_gauss": float(np_state[4]),
        "python_version": int(py_state[0]),
        "python_state": torch.tensor(py_state[1], dtype=torch.int64),
        "python_gauss": py_state[2] if py_state[2] is None else float(py_state[2]),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def set_rng_state(state: dict[str, Any]) -> None:
    """Restores what :func:`rng_state` captured."""
    torch.set_rng_state(state["torch"].cpu())
    np.random.set_state(
        (
            "MT19937",
            state["numpy_keys"].numpy().astype(np.uint32),
            int(state["numpy_pos"]),
            int(state["numpy_has_gauss"]),
            float(state["numpy_gauss"]),
        )
    )
    random.setstate(
        (
            int(state["python_version"]),
            tuple(int(x) for x in state["python_state"].tolist()),
            state["python_gauss"],
        )
    )
    if "cuda" in state and torch.cuda.is_available():
        n = min(len(state["cuda"]), torch.cuda.device_count())
        torch.cuda.set_rng_state_all([s.cpu() for s in state["cuda"][:n]])


def package_versions() -> dict[str, str]:
    """Versions of Python and the packages a run depends on."""
    out = {"python": platform.python_version()}
    for pkg in ("egogeom", "torch", "torchvision", "numpy", "kornia", "tyro"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "absent"
    return out


def save_checkpoint(
    path: Path | str,
    *,
    model: nn.Module,
    optimizer: torch.optim.Optimizer | None,
    scheduler: Any | None,
    config: dict[str, Any],
    progress: dict[str, int | float],
    extra: dict[str, Any] | None = None,
    scaler: torch.amp.GradScaler | None = None,
) -> Path:
    """Writes a checkpoint atomically.

    Args:
        model: the (unwrapped) model; its ``state_dict`` is stored.
        scaler: the mixed-precision loss scaler; its state is stored when it is enabled.
        config: the run's config as a JSON-ready dict (stored as a JSON string).
        progress: counters, e.g. ``{"epoch": e, "batch": b, "global_step": s}``: the next step
            to run is batch ``b`` of epoch ``e``.
        extra: further weights-only-safe values (tensors, numbers, strings, lists, dicts).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FORMAT,
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "scheduler": scheduler.state_dict() if scheduler is not None else None,
        "scaler": scaler.state_dict() if scaler is not None and scaler.is_enabled() else None,
        "config_json": json.dumps(config, sort_keys=True, default=str),
        "versions": package_versions(),
        "progress": dict(progress),
        "rng": rng_state(),
        "extra": extra or {},
    }
    with atomic_path(path) as tmp:
        torch.save(blob, tmp)
    return path


def load_checkpoint(path: Path | str, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Loads a checkpoint with ``weights_only=True`` (no code is unpickled)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint: no file {path}")
    try:
        blob = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises RuntimeError, UnpicklingError, EOFError, ... by cause
        if isinstance(e, pickle.UnpicklingError):
            reason = "not a weights-only torch file: corrupt, or another kind of file"
        else:  # torch's messages run over many lines: the first says what broke
            lines = str(e).strip().splitlines() or [""]
            reason = f"{type(e).__name__}: {lines[0][:160]}"
        raise CheckpointError(f"checkpoint: {path} cannot be read ({reason})") from e
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint: {path} is not an {FORMAT} checkpoint")
    return blob


def newest_valid_checkpoint(
    folder: Path | str, map_location: str | torch.device = "cpu"
) -> tuple[Path, dict[str, Any]] | None:
    """``(path, blob)`` of ``last.pt`` in ``folder``, or, when it does not load, of the newest
    ``epoch_NNN.pt`` that does (each skipped file is named in a warning); ``None`` when the
    folder holds no checkpoint. Raises :class:`CheckpointError` when none of them loads."""
    folder = Path(folder)
    if not folder.is_dir():
        return None
    epochs = [
        (int(m.group(1)), p)
        for p in folder.iterdir()
        if (m := re.fullmatch(r"epoch_(\d+)\.pt", p.name)) and p.is_file()
    ]
    candidates = [folder / "last.pt"] if (folder / "last.pt").is_file() else []
    candidates += [p for _, p in sorted(epochs, reverse=True)]
    errors = []
    for path in candidates:
        try:
            return path, load_checkpoint(path, map_location)
        except CheckpointError as e:
            errors.append(str(e))
            warnings.warn(f"{e}; trying an older checkpoint", RuntimeWarning, stacklevel=2)
    if errors:
        raise CheckpointError("resume: no checkpoint loads: " + "; ".join(errors))
    return None


def checkpoint_config(blob: dict[str, Any]) -> dict[str, Any]:
    """The run config stored in a checkpoint (a dict)."""
    return json.loads(blob["config_json"])


def restore(
    blob: dict[str, Any],
    model: nn.Module,
    optimizer: torch.optim.Optimizer | None = None,
    scheduler: Any | None = None,
    *,
    rng: bool = True,
    scaler: torch.amp.GradScaler | None = None,
) -> dict[str, int | float]:
    """Loads the states into ``model`` / ``optimizer`` / ``scheduler`` / an enabled ``scaler``
    (and the RNGs); returns the progress counters. A scaler the checkpoint has no state for
    (a run that trained in another precision) keeps its initial state."""
    model.load_state_dict(blob["model"])
    if optimizer is not None and blob.get("optimizer") is not None:
        optimizer.load_state_dict(blob["optimizer"])
    if scheduler is not None and blob.get("scheduler") is not None:
        scheduler.load_state_dict(blob["scheduler"])
    if scaler is not None and scaler.is_enabled() and blob.get("scaler"):
        scaler.load_state_dict(blob["scaler"])
    if rng:
        set_rng_state(blob["rng"])
    return dict(blob["progress"])
