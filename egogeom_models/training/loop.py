"""The training loop over any :class:`~egogeom_models.base.PoseModel`.

One function, :func:`train`, for one process or many (``torchrun``): AdamW with a constant,
cosine (both with optional warm-up) or OneCycle schedule, optional mixed precision
(:mod:`~egogeom_models.training.amp`) and gradient clipping, SyncBatchNorm under DDP on CUDA, a
checkpoint at every epoch end (and every ``checkpoint_every`` steps), exact resume from
``out/checkpoints/last.pt``, a JSONL log (losses, lr and gradient norm every ``log_every``
steps, validation metrics every ``eval_every`` epochs; optionally mirrored to TensorBoard), the
checkpoint of the best validation ``best_metric`` as ``checkpoints/best.pt``, a tqdm bar with
the run's ETA on rank 0, and evaluation with :func:`~egogeom_models.training.evaluate.evaluate`.

Exact resume: the epoch's order is a function of ``(seed, epoch)``
(:class:`~egogeom_models.data.ResumableSampler`), a checkpoint records the next batch and the
RNG states, and the optimizer/scheduler/loss-scaler states are restored, so a resumed run takes
the same steps as an uninterrupted one (bitwise on CPU, in every precision).

Run folder: ``config.json``, ``log.jsonl``, ``checkpoints/{last,epoch_NNN,best}.pt``,
``eval.json``, ``tensorboard/``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import random
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import ConcatDataset

from egogeom.io import FrameDataset
from egogeom.io.writer import atomic_write_bytes
from egogeom.metrics import METRICS, EvaluationResult
from egogeom_models.augment import augment_images
from egogeom_models.base import PoseModel
from egogeom_models.config import learned_from, to_dict
from egogeom_models.data import (
    CachedPredictions,
    MemoizedItems,
    ResumableSampler,
    build_dataset,
    jointset_name,
    make_loader,
    model_needs,
    split_sequences,
)
from egogeom_models.distributed import (
    DistInfo,
    all_reduce_mean,
    barrier,
    convert_sync_batchnorm,
    init_distributed,
    wrap_ddp,
)
from egogeom_models.nn.pretrained import load_pretrained
from egogeom_models.registry import build_model
from egogeom_models.training.amp import (
    autocast_context,
    check_precision,
    float32_outputs,
    grad_scaler,
    optimizer_step,
)
from egogeom_models.training.checkpoint import (
    CheckpointError,
    checkpoint_config,
    load_checkpoint,
    newest_valid_checkpoint,
    restore,
    save_checkpoint,
)
from egogeom_models.training.evaluate import evaluate, to_device
from egogeom_models.training.logging import JSONLLogger, require_tensorboard

__all__ = [
    "TrainResult",
    "train",
    "split_sequences",  # re-exported from egogeom_models.data
    "seed_everything",
    "build_optimizer",
    "num_threads",
]

#: What a run trains on: a dataset of :func:`build_dataset`, or its items memoized.
TrainSet = FrameDataset | CachedPredictions | ConcatDataset[dict[str, Any]] | MemoizedItems

# Fields whose change makes a checkpoint another run's (the rest may change on resume; so may
# the data fields that only say where files live, config.LOCATION_FIELDS).
_RUN_IDENTITY = ("model", "data", "seed")


@dataclass
class TrainResult:
    """What :func:`train` returns (on every rank).

    Attributes:
        module: the trained model (unwrapped from DDP), on ``device``, in eval mode.
        checkpoint: the last checkpoint written (``None`` if none).
        epoch: epochs completed; global_step: optimizer steps taken in total.
        history: this process's per-step records ``{"global_step", "epoch", "loss", ...parts}``
            of the steps run in this call.
        eval: the evaluation on ``eval_sequences`` after training (rank 0; else ``None``).
        device, is_main: where it ran, and whether this is rank 0.
        seconds: wall time of this call.
    """

    module: PoseModel
    checkpoint: Path | None
    epoch: int
    global_step: int
    history: list[dict[str, float]] = field(default_factory=list)
    eval: EvaluationResult | None = None
    device: torch.device = torch.device("cpu")
    is_main: bool = True
    seconds: float = 0.0


def seed_everything(seed: int) -> None:
    """Seeds torch (all devices), numpy's global generator and ``random``."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


class _OneCycle(torch.optim.lr_scheduler.OneCycleLR):
    """torch's ``OneCycleLR`` whose loaded state keeps this run's length: a resumed run whose
    ``epochs`` grew stretches the rest of the schedule to the new end (as cosine does)."""

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        shape = {k: self.__dict__[k] for k in ("total_steps", "_schedule_phases")}
        super().load_state_dict(state_dict)
        self.__dict__.update(shape)


def build_optimizer(
    model: nn.Module, optim: Any, total_steps: int
) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LRScheduler]:
    """AdamW with the config's lr/weight decay/betas and its schedule (stepped once per
    optimizer step over ``total_steps``): (warm-up +) constant or cosine, or torch's
    ``OneCycleLR`` with ``max_lr = optim.lr`` (see :class:`~egogeom_models.config.OptimConfig`)."""
    params = [p for p in model.parameters() if p.requires_grad]
    # the fused kernel: one pass over all parameters (7.5 -> 1.2 ms a step for the cpu preset's
    # 174k parameters on one core); it needs floating parameters on a device it supports
    fused = bool(params) and all(
        p.is_floating_point() and p.device.type in ("cpu", "cuda") for p in params
    )
    opt = torch.optim.AdamW(
        params,
        lr=optim.lr,
        weight_decay=optim.weight_decay,
        betas=tuple(optim.betas),
        fused=fused or None,
    )
    warm, total, kind = int(optim.warmup_steps), max(int(total_steps), 1), optim.schedule
    if kind == "onecycle":
        return opt, _OneCycle(
            opt,
            max_lr=optim.lr,
            total_steps=total,
            pct_start=optim.pct_start,
            div_factor=optim.div_factor,
            final_div_factor=optim.final_div_factor,
            cycle_momentum=optim.cycle_momentum,
        )

    def factor(step: int) -> float:
        if warm and step < warm:
            return (step + 1) / warm
        if kind == "cosine":
            p = min((step - warm) / max(total - warm, 1), 1.0)
            return 0.5 * (1.0 + math.cos(math.pi * p))
        return 1.0

    return opt, torch.optim.lr_scheduler.LambdaLR(opt, factor)


def _identity(d: dict[str, Any], optim: bool = True) -> dict[str, Any]:
    """What a resumed run must share with its checkpoint: model, data, seed and (unless
    ``allow_changed_optim``) the optimizer and schedule. ``epochs`` may grow (train longer; a
    cosine schedule then stretches to the new end) and the evaluation batch may change."""
    ident = learned_from(d, _RUN_IDENTITY)
    if optim:
        free = ("epochs", "eval_batch_size")
        ident["optim"] = {k: v for k, v in (d.get("optim") or {}).items() if k not in free}
        ident["optim"]["precision"] = d.get("precision", "32")  # how it steps, too
    return ident


def _check_resumable(
    ckpt: Path,
    blob: dict[str, Any],
    config: dict[str, Any],
    train_sequences: Sequence[str],
    allow_changed_optim: bool,
) -> None:
    """Raises ``ValueError`` unless ``blob`` (from ``ckpt``) is a checkpoint of this run."""
    check_optim = not allow_changed_optim
    a, b = _identity(checkpoint_config(blob), check_optim), _identity(config, check_optim)
    if a != b:
        diff = [k for k in a if a[k] != b.get(k)]
        if diff == ["optim"]:
            keys = set(a["optim"]) | set(b["optim"])
            changed = sorted(k for k in keys if a["optim"].get(k) != b["optim"].get(k))
            raise ValueError(
                f"resume: {ckpt} was trained with other optimizer settings ({changed}); "
                "pass --allow-changed-optim to continue with the new ones"
            )
        raise ValueError(f"resume: {ckpt} belongs to another run (differs in {diff})")
    seen = blob.get("extra", {}).get("train_sequences")
    if seen is not None and sorted(seen) != sorted(train_sequences):
        # e.g. a cross-training fold re-run with another k: resuming would leak data
        raise ValueError(f"resume: {ckpt} was trained on other sequences ({sorted(seen)})")


def _optimizer_record(
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.LRScheduler,
    scaler: torch.amp.GradScaler,
    optim: Any,
) -> dict[str, float]:
    """The optimizer's state in a log record: ``lr`` (of the next step), ``beta1`` when
    OneCycle cycles it, the loss scale ``grad_scale`` under ``16-mixed``."""
    rec = {"lr": float(sched.get_last_lr()[0])}
    if optim.schedule == "onecycle" and optim.cycle_momentum:
        rec["beta1"] = float(opt.param_groups[0]["betas"][0])
    if scaler.is_enabled():
        rec["grad_scale"] = float(scaler.get_scale())
    return rec


def _train_step(
    model: nn.Module,
    module: PoseModel,
    batch: dict[str, Any],
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.LRScheduler,
    scaler: torch.amp.GradScaler,
    cfg: Any,
    device: torch.device,
) -> tuple[torch.Tensor, dict[str, float], torch.Tensor]:
    """One optimizer step on ``batch``: the forward (``model``, maybe DDP) under the run's
    autocast, the loss in float32, backward, unscaling, clipping, the step; the schedule steps
    with the optimizer (a step the loss scaler skips holds it). ``(loss, parts, grad norm)``."""
    with autocast_context(cfg.precision, device):
        out = model(batch)
    loss, parts = module.loss(batch, float32_outputs(out))
    norm, stepped = optimizer_step(loss, module.parameters(), opt, scaler, cfg.optim.grad_clip)
    if stepped:
        sched.step()
    return loss, parts, norm


def _maybe_save_best(
    res: EvaluationResult,
    metric: str,
    epoch: int,
    best: float | None,
    save: Callable[[dict[str, Any]], None],
) -> float | None:
    """``save({"metric", "value", "epoch"})`` when validation ``res`` beats ``best``; returns the
    best value so far."""
    value = res.metrics.get(metric)
    if value is None:
        raise ValueError(
            f"best_metric: the validation gave no {metric} (its metrics: {res.metrics})"
        )
    if not _is_better(metric, float(value), best):
        return best
    save({"metric": metric, "value": float(value), "epoch": epoch})
    return float(value)


def _is_better(metric: str, value: float, best: float | None) -> bool:
    """Whether ``value`` of ``metric`` beats ``best`` (percentages: higher; the rest: lower)."""
    if not math.isfinite(value):
        return False
    if best is None:
        return True
    return value > best if METRICS[metric] == "%" else value < best


def _best_so_far(path: Path, metric: str) -> float | None:
    """The ``metric`` value recorded in ``path`` (a ``best.pt`` of this run), ``None`` when there
    is none (or it records another metric); an unreadable file is named in a warning and will
    be replaced at the next validation."""
    if not path.is_file():
        return None
    try:
        best = load_checkpoint(path)["extra"].get("best") or {}
    except CheckpointError as e:
        warnings.warn(f"{e}; the next validation replaces it", RuntimeWarning, stacklevel=3)
        return None
    return float(best["value"]) if best.get("metric") == metric else None


def _default_factory(cfg: Any) -> Callable[[], PoseModel]:
    return lambda: build_model(cfg.model)


def _config_dict(cfg: Any) -> dict[str, Any]:
    try:
        return to_dict(cfg)
    except TypeError:  # a model config outside the registry (tests): plain dataclass fields
        return json.loads(json.dumps(dataclasses.asdict(cfg), default=str))


def train(
    cfg: Any,
    *,
    train_sequences: Sequence[str] | None = None,
    eval_sequences: Sequence[str] | None = None,
    model_factory: Callable[[], PoseModel] | None = None,
    dist_info: DistInfo | None = None,
) -> TrainResult:
    """Trains ``cfg.model`` (or ``model_factory()``) on ``train_sequences``.

    Args:
        cfg: a :class:`~egogeom_models.config.TrainConfig`.
        train_sequences: default: the training split of ``cfg.data`` (test and validation
            actors excluded).
        eval_sequences: evaluated after the last epoch (result in ``eval.json`` and
            :attr:`TrainResult.eval`); default: none. Per-epoch validation uses
            ``cfg.data.val_actors``.
        model_factory: builds the model (default: the registry, from ``cfg.model``). The model
            reads cached predictions when its ``inputs`` contain ``initial_cam``, images when
            they contain ``images``.
        dist_info: the process group (default: :func:`init_distributed` from the environment).
    """
    with num_threads(getattr(cfg, "num_threads", None)):
        return _train(cfg, train_sequences, eval_sequences, model_factory, dist_info)


@contextlib.contextmanager
def num_threads(n: int | None) -> Iterator[None]:
    """Sets torch's intra-op thread count inside the block (``None``: unchanged)."""
    before = torch.get_num_threads()
    if n:
        torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _train(
    cfg: Any,
    train_sequences: Sequence[str] | None,
    eval_sequences: Sequence[str] | None,
    model_factory: Callable[[], PoseModel] | None,
    dist_info: DistInfo | None,
) -> TrainResult:
    t_start = time.time()
    if Path(cfg.out).exists() and not Path(cfg.out).is_dir():
        raise ValueError(f"out: {cfg.out} is a file, expected a run folder")
    info = dist_info or init_distributed(cfg.device)
    device, main = info.device, info.is_main
    if train_sequences is None or cfg.data.val_actors:
        split_train, val_seqs, _ = split_sequences(cfg.data)
        train_sequences = split_train if train_sequences is None else train_sequences
    else:
        val_seqs = []
    train_sequences = list(train_sequences)
    if not train_sequences:
        raise ValueError("train: no training sequences")
    leak = set(train_sequences) & set(val_seqs)
    if leak:
        raise ValueError(f"train: validation sequences {sorted(leak)} are in the training set")
    if info.device.type == "cuda" and cfg.deterministic:
        torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = True, False
    if cfg.tensorboard:
        require_tensorboard()  # on every rank, before any work

    seed_everything(cfg.seed)
    module = (model_factory or _default_factory(cfg))().to(device)
    check_precision(cfg.precision, device, module)
    if getattr(cfg, "channels_last", False):
        module = module.to(memory_format=torch.channels_last)
    module = convert_sync_batchnorm(module, info, cfg.sync_batchnorm)
    needs = model_needs(module)
    train_ds: TrainSet
    if cfg.data.num_workers == 0 and (not needs["images"] or cfg.data.image_cache_mb > 0):
        # the items are the same every epoch (augmentation acts on the batch): built once.
        # Image items take the decoded-frame budget instead of the reader's frame cache, which
        # would hold the same frames a second time. (With loader workers each process would
        # fill its own copy, so those keep building them.)
        budget = int(cfg.data.image_cache_mb * 2**20) if needs["images"] else None
        data = dataclasses.replace(cfg.data, image_cache_mb=0.0) if needs["images"] else cfg.data
        train_ds = MemoizedItems(build_dataset(data, train_sequences, train=True, **needs), budget)
    else:
        train_ds = build_dataset(cfg.data, train_sequences, train=True, **needs)

    world = info.world_size
    if cfg.optim.batch_size % world:
        raise ValueError(
            f"optim.batch_size: {cfg.optim.batch_size} is not divisible by the {world} processes"
        )
    per_rank = cfg.optim.batch_size // world
    sampler = ResumableSampler(
        len(train_ds),
        num_replicas=world,
        rank=info.rank,
        shuffle=True,
        seed=cfg.seed,
        drop_last=False,
    )
    steps_per_epoch = sampler.per_rank() // per_rank
    if steps_per_epoch < 1:
        raise ValueError(
            f"train: {len(train_ds)} windows give no full batch of {cfg.optim.batch_size} "
            f"over {world} process(es)"
        )
    total_steps = steps_per_epoch * cfg.optim.epochs
    if cfg.max_steps is not None:
        total_steps = min(total_steps, int(cfg.max_steps))
    opt, sched = build_optimizer(module, cfg.optim, steps_per_epoch * cfg.optim.epochs)
    scaler = grad_scaler(cfg.precision, device)

    out = Path(cfg.out)
    ckpt_dir = out / "checkpoints"
    last = ckpt_dir / "last.pt"
    best_path = ckpt_dir / "best.pt"
    tb_dir = out / "tensorboard" if cfg.tensorboard else None
    logger = JSONLLogger(out / "log.jsonl", enabled=main, tensorboard=tb_dir)
    config = _config_dict(cfg)
    epoch, batch_in_epoch, global_step = 0, 0, 0
    best: float | None = None  # the best validation value so far (rank 0)
    resume_from = newest_valid_checkpoint(ckpt_dir) if cfg.resume else None
    if resume_from is not None:
        ckpt, blob = resume_from
        _check_resumable(ckpt, blob, config, train_sequences, cfg.allow_changed_optim)
        prog = restore(blob, module, opt, sched, scaler=scaler)
        epoch, batch_in_epoch, global_step = (
            int(prog["epoch"]),
            int(prog["batch"]),
            int(prog["global_step"]),
        )
        best = _best_so_far(best_path, cfg.best_metric) if main else None
        logger.truncate_after(global_step)
        logger.log("resume", global_step=global_step, epoch=epoch, batch=batch_in_epoch)
    else:
        # A fresh run starts from the trunks' pretrained weights (a resumed one from its
        # checkpoint, so the source need not exist then). Every rank loads them: the same file
        # on every node, and no rank waits on another's download.
        pretrained = load_pretrained(module)
        if main:
            logger.path.unlink(missing_ok=True)  # a fresh run starts a fresh log
            best_path.unlink(missing_ok=True)  # and a fresh best
            if pretrained:
                logger.log("pretrained", global_step=0, loaded=pretrained)
    if main:
        out.mkdir(parents=True, exist_ok=True)
        text = json.dumps(config, indent=2, sort_keys=True) + "\n"
        atomic_write_bytes(out / "config.json", text.encode())
    barrier()

    model = wrap_ddp(module, info, find_unused_parameters=cfg.find_unused_parameters)
    val_loader = None
    if val_seqs:
        val_ds = build_dataset(cfg.data, val_seqs, **needs)
        vs = ResumableSampler(len(val_ds), num_replicas=world, rank=info.rank, shuffle=False)
        val_loader = make_loader(
            val_ds,
            vs,
            cfg.optim.eval_batch_size,
            num_workers=cfg.data.num_workers,
            pin_memory=device.type == "cuda",
        )
    jointset = jointset_name(cfg.data.joints)

    def checkpoint(path: Path, e: int, b: int, **extra: Any) -> Path:
        return save_checkpoint(
            path,
            model=module,
            optimizer=opt,
            scheduler=sched,
            scaler=scaler,
            config=config,
            progress={"epoch": e, "batch": b, "global_step": global_step},
            extra={"train_sequences": sorted(train_sequences), **extra},
        )

    def save_best(record: dict[str, Any]) -> None:
        checkpoint(best_path, record["epoch"], 0, best=record)
        logger.log("best", global_step=global_step, **record)

    from tqdm.auto import tqdm

    bar = tqdm(
        total=total_steps,
        initial=min(global_step, total_steps),
        disable=not (cfg.progress and main),
        dynamic_ncols=True,
        unit="step",
    )
    history: list[dict[str, float]] = []
    window: list[dict[str, float]] = []
    last_ckpt: Path | None = resume_from[0] if resume_from is not None else None
    stop = global_step >= total_steps
    module.train()
    sampler.set_epoch(epoch, skip=batch_in_epoch * per_rank)
    # one loader for the whole run: its workers persist, each pass follows the sampler's epoch
    loader = make_loader(
        train_ds,
        sampler,
        per_rank,
        num_workers=cfg.data.num_workers,
        drop_last=True,
        seed=cfg.seed,
        pin_memory=device.type == "cuda",
    )
    while epoch < cfg.optim.epochs and not stop:
        sampler.set_epoch(epoch, skip=batch_in_epoch * per_rank)
        bar.set_description(f"epoch {epoch + 1}/{cfg.optim.epochs}")
        for batch in loader:
            batch = to_device(batch, device)
            d = cfg.data
            if (d.photometric or d.channel_shuffle or d.cutout) and "images" in batch:
                # a pure function of (seed, rank, step): resumed runs see the same images
                key = (cfg.seed * 1_000_003 + info.rank) * 1_000_003 + global_step
                batch["images"] = augment_images(
                    batch["images"], key, d.photometric, d.channel_shuffle, d.cutout
                )
            loss, parts, norm = _train_step(model, module, batch, opt, sched, scaler, cfg, device)
            global_step += 1
            batch_in_epoch += 1
            rec = {
                "global_step": global_step,
                "epoch": epoch,
                "loss": float(loss.detach()),
                **{k: float(v) for k, v in parts.items()},
                "grad_norm": float(norm),
            }
            history.append(rec)
            window.append(rec)
            bar.update(1)
            if main:
                bar.set_postfix(loss=f"{rec['loss']:.4g}")
            if global_step % max(cfg.log_every, 1) == 0:
                means = {
                    k: sum(r[k] for r in window) / len(window)
                    for k in window[0]
                    if k not in ("global_step", "epoch")
                }
                means = all_reduce_mean(means, device)
                logger.log(
                    "train",
                    global_step=global_step,
                    epoch=epoch,
                    **_optimizer_record(opt, sched, scaler, cfg.optim),
                    **means,
                )
                window = []
            if global_step >= total_steps:
                stop = True
            if main and (
                stop or (cfg.checkpoint_every and global_step % cfg.checkpoint_every == 0)
            ):
                if batch_in_epoch < steps_per_epoch:
                    last_ckpt = checkpoint(last, epoch, batch_in_epoch)
            if stop:
                break
        if batch_in_epoch >= steps_per_epoch:  # the epoch is complete
            epoch, batch_in_epoch = epoch + 1, 0
            if main:
                checkpoint(ckpt_dir / f"epoch_{epoch:03d}.pt", epoch, 0)
                last_ckpt = checkpoint(last, epoch, 0)
            if val_loader is not None and (
                epoch % max(cfg.eval_every, 1) == 0 or epoch == cfg.optim.epochs
            ):
                res = evaluate(
                    model, val_loader, device=device, jointset=jointset, fps=cfg.data.fps
                )
                if res is not None:
                    logger.log("val", global_step=global_step, epoch=epoch, **res.metrics)
                    best = _maybe_save_best(res, cfg.best_metric, epoch, best, save_best)
                module.train()
        barrier()
    bar.close()
    del loader  # its persistent workers end here

    module.eval()
    result = None
    if eval_sequences:
        ev_ds = build_dataset(cfg.data, list(eval_sequences), **needs)
        es = ResumableSampler(len(ev_ds), num_replicas=world, rank=info.rank, shuffle=False)
        ev_loader = make_loader(
            ev_ds,
            es,
            cfg.optim.eval_batch_size,
            num_workers=cfg.data.num_workers,
            pin_memory=device.type == "cuda",
        )
        result = evaluate(
            model,
            ev_loader,
            device=device,
            jointset=jointset,
            fps=cfg.data.fps,
            progress=cfg.progress and main,
        )
        if result is not None and main:
            result.to_json(out / "eval.json")
            logger.log("eval", global_step=global_step, epoch=epoch, **result.metrics)
    logger.close()
    barrier()
    return TrainResult(
        module=module,
        checkpoint=last_ckpt,
        epoch=epoch,
        global_step=global_step,
        history=history,
        eval=result,
        device=device,
        is_main=main,
        seconds=time.time() - t_start,
    )
