"""Cross-training caching (paper Sec. 4.4): realistic first-stage errors for the second stage.

The training sequences are split into ``k`` folds by actor (:func:`egogeom.io.folds_by_actor`).
For each fold a fresh first-stage model is trained on the other ``k - 1`` folds and predicts the
held-out fold; the test sequences get predictions from the final model, trained on all training
sequences. So every cached prediction comes from a model that never saw its sequence, and a
refiner trained on the cache sees the errors it will meet at test time.

The cache files, their layout and the freshness check are :mod:`egogeom_models.cache_store`.
``V`` is 2 for a stereo backbone (``predict_views``: each view in its own camera frame) and 1
otherwise (the left camera). A sidecar with ``"in_sample": true`` marks a cache written on
purpose from the producing model's own training sequences (the no-cross-training rows of the
ablations); :class:`~egogeom_models.data.CachedPredictions` refuses any other such leak.

An action whose ``meta.json`` matches the run's config hash is not recomputed, and fold
trainings resume from their checkpoints, so a killed caching run continues where it stopped.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from egogeom.io import folds_by_actor, list_sequences, split_by_actor
from egogeom_models.base import PoseModel
from egogeom_models.cache_store import (
    cache_dir,
    config_hash,
    read_cache,
    stale_sequences,
    write_cache,
)
from egogeom_models.config import learned_from, to_dict
from egogeom_models.data import (
    ResumableSampler,
    build_dataset,
    jointset_name,
    make_loader,
    model_needs,
)
from egogeom_models.distributed import barrier
from egogeom_models.training.evaluate import to_device
from egogeom_models.training.loop import num_threads, train

__all__ = [
    "CacheReport",
    "cache_dir",
    "config_hash",
    "cross_train_cache",
    "read_cache",
    "write_cache",
    "cache_predictions",
]


@torch.no_grad()
def cache_predictions(
    model: PoseModel,
    data: Any,
    sequences: Sequence[str],
    name: str,
    meta: dict[str, Any],
    *,
    cache_root: Path | str | None = None,
    batch_size: int = 16,
    device: str | torch.device = "cpu",
    progress: bool = False,
) -> list[tuple[str, str]]:
    """Predicts every window of ``sequences`` with ``model`` and writes one cache per action.

    Rows are the windows' last frames (all frames when ``data.window == 1``, stride 1). A model
    with ``predict_views(batch, out) -> (B, V, J, 3)`` (the stereo backbone) caches every view in
    its own camera frame, ``(n, V, J, 3)``; any other model its ``predict_camera``, ``(n, 1, J,
    3)``. Returns the ``(sequence, action)`` pairs written.
    """
    if not sequences:
        return []
    needs = model_needs(model)
    if needs["cached"]:
        raise ValueError("cache_predictions: the model reads cached predictions itself")
    ds = build_dataset(data, sequences, **needs)
    sampler = ResumableSampler(len(ds), shuffle=False)
    loader = make_loader(ds, sampler, batch_size, num_workers=data.num_workers)
    from tqdm.auto import tqdm

    views = getattr(model, "predict_views", None)
    rows: dict[tuple[str, str], tuple[list[np.ndarray], list[np.ndarray]]] = {}
    was = model.training
    model.eval()
    try:
        for batch in tqdm(loader, desc=f"cache {name}", disable=not progress, leave=False):
            batch = to_device(batch, device)
            out = model(batch)
            # (B, V, J, 3) every view in its camera frame, or (B, 1, J, 3) the left one
            pred = views(batch, out) if views is not None else model.predict_camera(batch, out)
            p = pred.detach().to("cpu", torch.float32).numpy()
            if views is None:
                p = p[:, None]
            last = batch["frames"][:, -1].numpy()
            for b, (s, a) in enumerate(zip(batch["sequence"], batch["action"], strict=True)):
                js, fs = rows.setdefault((s, a), ([], []))
                js.append(p[b])
                fs.append(last[b : b + 1])
    finally:
        model.train(was)
    root = Path(cache_root) if cache_root is not None else Path(data.root)
    for (s, a), (js, fs) in rows.items():
        write_cache(
            cache_dir(root, s, a, name),
            np.stack(js, 0),  # (n, V, J, 3), view 0 left
            np.concatenate(fs),
            {
                **meta,
                "sequence": s,
                "action": a,
                "joints": jointset_name(data.joints),  # the viewer names the cached joints
                "written": time.strftime("%Y-%m-%dT%H:%M:%S"),
            },
        )
    return sorted(rows)


@dataclass
class CacheReport:
    """What :func:`cross_train_cache` did.

    Attributes:
        folds: the training sequences of each fold (held out in turn).
        test: the held-out test sequences (predicted by the final model).
        trained_on: run name (``fold0``, ..., ``final``) -> the sequences its model saw.
        written: run name -> the ``(sequence, action)`` caches it wrote (skipped: already done).
        final_checkpoint: the final model's last checkpoint.
    """

    folds: list[list[str]]
    test: list[str]
    trained_on: dict[str, list[str]] = field(default_factory=dict)
    written: dict[str, list[tuple[str, str]]] = field(default_factory=dict)
    final_checkpoint: Path | None = None


def cross_train_cache(
    cfg: Any,
    *,
    k: int = 3,
    name: str | None = None,
    test_sequences: Sequence[str] | None = None,
    model_factory: Callable[[], PoseModel] | None = None,
    final: bool = True,
    jobs: int = 1,
) -> CacheReport:
    """Cross-training caching of a first-stage model (paper Sec. 4.4).

    Args:
        cfg: a :class:`~egogeom_models.config.TrainConfig` of the first-stage model; runs go to
            ``cfg.out/fold<i>`` and ``cfg.out/final``; the cache to ``cfg.data.cache_root`` (or
            the dataset) under ``name`` (default ``cfg.data.cache_name``).
        k: folds by actor over the training sequences (``cfg.data.test_actors`` excluded).
        test_sequences: override the test split (default: every sequence of the test actors).
        model_factory: builds a fresh model per run (default: the registry, from ``cfg.model``).
        final: also train the final model on all training data and cache the test split.
        jobs: runs trained at the same time, each in its own (spawned) process; on a small
            machine give each ``cfg.num_threads = 1``. ``model_factory`` must then be picklable
            (a module-level function). One process per machine under ``torchrun``: keep 1.
    """
    name = name or cfg.data.cache_name
    root = Path(cfg.data.root)
    # Validation actors are training actors here: their cache comes from the fold that holds
    # them out, so a refiner can validate on them; fold runs themselves do not validate.
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, val_actors=()))
    if test_sequences is None:
        train_seqs, test_seqs = split_by_actor(root, cfg.data.test_actors)
    else:
        test_seqs = list(test_sequences)
        train_seqs = [s for s in list_sequences(root) if s not in test_seqs]
    folds = folds_by_actor(root, k, train_seqs)
    hashed = learned_from(to_dict(cfg), ("model", "data", "optim", "seed"))
    hashed["k"] = k
    h = config_hash(hashed)
    report = CacheReport(folds=folds, test=list(test_seqs))
    out_root = Path(cfg.out)

    runs: list[tuple[str, list[str], list[str]]] = []
    for i, held in enumerate(folds):
        runs.append((f"fold{i}", [s for s in train_seqs if s not in held], held))
    if final:
        runs.append(("final", list(train_seqs), list(test_seqs)))

    work: list[_Run] = []
    for run, seen, predict_on in runs:
        report.trained_on[run] = seen
        overlap = sorted(set(seen) & set(predict_on))
        if overlap:  # cannot happen with disjoint folds; guards the bookkeeping itself
            raise RuntimeError(
                f"cross_train_cache: {run} would predict its own training data {overlap}"
            )
        todo = stale_sequences(cfg.data.root, cfg.data.cache_root, predict_on, name, h)
        report.written[run] = []
        if not todo and run != "final":  # the final run is resumed anyway: its checkpoint is wanted
            continue
        run_cfg = dataclasses.replace(cfg, out=out_root / run, resume=True)
        work.append(_Run(run_cfg, run, seen, todo, name, h, model_factory))

    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise ValueError(f"jobs: expected a positive integer, got {jobs!r}")
    if jobs > 1 and _world_size() > 1:
        raise ValueError("jobs: parallel fold runs are for one machine; under torchrun use jobs=1")
    if jobs == 1 or len(work) < 2:
        for w in work:
            done = _train_and_cache(w)
            report.written[w.run] = done[0]
            if w.run == "final":
                report.final_checkpoint = done[1]
            barrier()
        return report

    # Runs are independent: train them side by side in spawned processes (one run per process,
    # each on cfg.num_threads threads), the largest first so that the pool drains evenly.
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    quiet = [dataclasses.replace(w, cfg=dataclasses.replace(w.cfg, progress=False)) for w in work]
    quiet.sort(key=lambda w: -len(w.seen))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(_train_and_cache, w): w.run for w in quiet}
        for fut in as_completed(futures):
            run = futures[fut]
            written, ckpt = fut.result()  # re-raises a run's error here
            report.written[run] = written
            if run == "final":
                report.final_checkpoint = ckpt
            if cfg.progress:
                print(
                    f"cross-training: {run} trained and cached "
                    f"({len(written)} actions, {time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
    return report


@dataclass(frozen=True)
class _Run:
    """One run of :func:`cross_train_cache` (picklable: parallel runs go to other processes)."""

    cfg: Any
    run: str
    seen: list[str]
    todo: list[str]
    name: str
    hash: str
    model_factory: Callable[[], PoseModel] | None


def _world_size() -> int:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return int(torch.distributed.get_world_size())
    return int(os.environ.get("WORLD_SIZE", "1"))


def _train_and_cache(w: _Run) -> tuple[list[tuple[str, str]], Path | None]:
    """Trains (or resumes) one run, then caches its predictions on ``w.todo``."""
    cfg = w.cfg
    result = train(cfg, train_sequences=w.seen, eval_sequences=None, model_factory=w.model_factory)
    written: list[tuple[str, str]] = []
    if result.is_main and w.todo:
        meta = {
            "name": w.name,
            "run": w.run,
            "fold": w.run,
            "trained_on": sorted(w.seen),
            "config_hash": w.hash,
            "checkpoint": str(result.checkpoint),
            "epochs": result.epoch,
            "global_step": result.global_step,
        }
        with num_threads(getattr(cfg, "num_threads", None)):
            written = cache_predictions(
                result.module,
                cfg.data,
                w.todo,
                w.name,
                meta,
                cache_root=cfg.data.cache_root,
                batch_size=cfg.optim.eval_batch_size,
                device=result.device,
                progress=cfg.progress,
            )
    return written, result.checkpoint
