"""The learners as prediction sources of ``egogeom view --run`` (:mod:`egogeom.viz.predictions`).

Registered in ``pyproject.toml`` under the entry-point group ``egogeom.prediction_sources``, so
the core finds it without importing this package. :func:`load_sources` reads:

- a run folder (``RUN/checkpoints/last.pt``), a folder of runs (every ``**/checkpoints/last.pt``
  below it) or a checkpoint file: the model predicts every window of the action (eval mode,
  CPU) and, as the evaluation protocol does, its prediction in L is mapped to the world with the
  ground-truth left camera pose (:func:`~egogeom_models.training.evaluate.camera_to_world`);
  frames that end no window (a temporal model's first ones) have no prediction;
- a cache folder (``.../<sequence>/actions/<action>/cache/<name>``, holding ``predictions.npz``
  and ``meta.json``): the cache of the same name for the action shown, its left view mapped to
  the world the same way.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Subset

from egogeom import se3
from egogeom.io import FrameDataset, FrameReader, layout
from egogeom.skeleton import JOINT_SETS
from egogeom.viz.predictions import PredictionSource
from egogeom_models.cache_store import META, PREDICTIONS, cache_dir, read_cache
from egogeom_models.data import (
    CachedPredictions,
    ResumableSampler,
    build_dataset,
    jointset_name,
    make_loader,
    model_needs,
)
from egogeom_models.training.checkpoint import checkpoint_config, load_checkpoint
from egogeom_models.training.evaluate import camera_to_world, load_model, predict_batches

__all__ = ["load_sources", "checkpoint_source", "cache_source"]


def _checkpoints(path: Path) -> list[Path]:
    if path.is_file() and path.suffix == ".pt":
        return [path]
    if not path.is_dir():
        return []
    direct = path / "checkpoints" / "last.pt"
    return [direct] if direct.is_file() else sorted(path.glob("**/checkpoints/last.pt"))


def _label(ckpt: Path) -> str:
    run = ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent
    return run.name if ckpt.name == "last.pt" else f"{run.name}/{ckpt.stem}"


def checkpoint_source(
    checkpoint: Path, data_root: Path, sequence: str, action: str, name: str | None = None
) -> PredictionSource:
    """A checkpoint's predictions of ``sequence``/``action`` (module docstring)."""
    model, cfg = load_model(checkpoint, "cpu")
    data = dataclasses.replace(cfg.data, root=Path(data_root), num_workers=0)
    ds = build_dataset(data, [sequence], **model_needs(model))
    assert isinstance(ds, (FrameDataset, CachedPredictions))  # train=False: never mirrored
    rows = [i for i in range(len(ds)) if ds.locate(i)[1] == action]
    js = JOINT_SETS[jointset_name(data.joints)]
    n = FrameReader(data_root).n_frames(sequence, action)
    out = np.full((n, len(js), 3), np.nan)
    if rows:
        sub = Subset(ds, rows)
        loader = make_loader(sub, ResumableSampler(len(sub), shuffle=False), 8)
        for batch, pred in predict_batches(model, loader, "cpu"):
            world = camera_to_world(batch, pred).to(torch.float64).numpy()
            out[batch["frames"][:, -1].numpy()] = world
    return PredictionSource(name or _label(checkpoint), out, js)


def _cache_jointset(meta: dict[str, Any], n_joints: int, folder: Path) -> str:
    """The cache's joint set: its sidecar's ``joints``, else its checkpoint's data config, else
    the only predefined set with that many joints."""
    if "joints" in meta:
        return jointset_name(str(meta["joints"]))
    ckpt = Path(str(meta.get("checkpoint", "")))
    if ckpt.is_file():
        return jointset_name(checkpoint_config(load_checkpoint(ckpt))["data"]["joints"])
    fits = [k for k, js in JOINT_SETS.items() if len(js) == n_joints]
    if len(fits) != 1:
        raise ValueError(
            f"{folder}: cannot tell the joint set of {n_joints} cached joints (candidates "
            f"{fits}); its meta.json names neither 'joints' nor an existing checkpoint"
        )
    return fits[0]


def cache_source(folder: Path, data_root: Path, sequence: str, action: str) -> PredictionSource:
    """The cache named like ``folder`` for ``sequence``/``action`` (module docstring)."""
    parts = folder.resolve().parts
    if len(parts) < 6 or parts[-2] != "cache" or parts[-4] != "actions":
        raise ValueError(
            f"run: {folder} holds cached predictions but is not "
            "<root>/<sequence>/actions/<action>/cache/<name>"
        )
    name, root = folder.name, folder.resolve().parents[4]
    here = cache_dir(root, sequence, action, name)
    if not (here / PREDICTIONS).is_file():
        raise FileNotFoundError(f"run: no cache {name!r} for {sequence}/{action} under {root}")
    joints_cam, frames, meta = read_cache(here)
    arrays = FrameReader(data_root).action(sequence, action)
    T_wl = torch.from_numpy(np.asarray(arrays.poses[layout.VIEWS[0]], np.float64)[frames])
    world = se3.transform_points(T_wl, torch.from_numpy(joints_cam[:, 0]).double())
    js = JOINT_SETS[_cache_jointset(meta, joints_cam.shape[2], here)]
    out = np.full((arrays.n_frames, joints_cam.shape[2], 3), np.nan)
    out[frames] = world.numpy()
    return PredictionSource(f"cache {name}", out, js)


def load_sources(
    path: Path, data_root: Path, sequence: str, action: str
) -> list[PredictionSource] | None:
    """The sources behind ``path`` (module docstring); None when it is none of those."""
    path = Path(path)
    if (path / PREDICTIONS).is_file() and (path / META).is_file():
        return [cache_source(path, data_root, sequence, action)]
    ckpts = _checkpoints(path)
    if not ckpts:
        return None
    return [checkpoint_source(c, data_root, sequence, action) for c in ckpts]
