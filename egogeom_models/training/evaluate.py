"""The evaluation protocol, the same for every model.

A model's prediction of the window's last frame in the left camera frame L
(``predict_camera``, (B, J, 3)) is mapped to the world with the **ground-truth** left camera pose
of that frame (``T_world_cam[:, -1, 0]``) and compared with ``joints_world[:, -1]`` by
:class:`egogeom.metrics.Evaluator` (per sequence, action and frame). A rigid map leaves MPJPE
unchanged, and the floor metrics get the world's floor. Models only ever see tracked poses;
the ground truth enters here, after the prediction.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Literal

import torch
from torch import Tensor, nn
from torch.utils.data import DataLoader

from egogeom import se3
from egogeom.cameras.base import CameraModel
from egogeom.metrics import EvaluationResult, Evaluator
from egogeom_models.base import PoseModel
from egogeom_models.config import from_dict
from egogeom_models.data import (
    ResumableSampler,
    build_dataset,
    jointset_name,
    make_loader,
    model_needs,
    split_sequences,
)
from egogeom_models.distributed import gather_objects, is_distributed
from egogeom_models.registry import build_model
from egogeom_models.training.checkpoint import checkpoint_config, load_checkpoint

__all__ = [
    "to_device",
    "camera_to_world",
    "predict_batches",
    "evaluate",
    "load_model",
    "evaluate_split",
    "evaluate_checkpoint",
]


def to_device(batch: Mapping[str, Any], device: torch.device | str) -> dict[str, Any]:
    """Moves the tensors and cameras of a collated batch to ``device`` (lists stay)."""
    out: dict[str, Any] = {}
    for k, v in batch.items():
        if isinstance(v, Tensor):
            out[k] = v.to(device, non_blocking=True)
        elif isinstance(v, CameraModel):
            out[k] = v if v.device == torch.device(device) else v.to(device)
        else:
            out[k] = v
    return out


def camera_to_world(batch: Mapping[str, Any], pred_cam: Tensor) -> Tensor:
    """``(B, J, 3)`` predictions in L -> world, with the ground-truth ``T_world_cam[:, -1, 0]``."""
    T = batch["T_world_cam"][:, -1, 0].to(pred_cam)
    return se3.transform_points(T, pred_cam)


@torch.no_grad()
def predict_batches(
    model: PoseModel,
    loader: DataLoader,
    device: torch.device | str,
    *,
    progress: bool = False,
    desc: str = "predict",
) -> Iterator[tuple[dict[str, Any], Tensor]]:
    """Yields ``(batch on device, predict_camera (B, J, 3))`` in eval mode (restored after)."""
    from tqdm.auto import tqdm

    was = model.training
    model.eval()
    try:
        for batch in tqdm(loader, desc=desc, disable=not progress, leave=False, dynamic_ncols=True):
            batch = to_device(batch, device)
            out = model(batch)
            yield batch, model.predict_camera(batch, out)
    finally:
        model.train(was)


def evaluate(
    model: PoseModel | nn.parallel.DistributedDataParallel,
    loader: DataLoader,
    *,
    device: torch.device | str = "cpu",
    jointset: str = "mo2cap2",
    fps: float = 30.0,
    progress: bool = False,
    gather: bool = True,
) -> EvaluationResult | None:
    """Evaluates ``model`` on ``loader`` with the protocol above.

    Under DDP each rank predicts its shard; rank 0 gathers every frame and returns the result,
    the other ranks return ``None`` (``gather=False``: each rank evaluates its own share).
    Duplicated frames (sampler padding, overlapping windows) are counted once.
    """
    inner = model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model
    chunks = []
    for batch, pred in predict_batches(inner, loader, device, progress=progress, desc="eval"):
        world = camera_to_world(batch, pred).to("cpu", torch.float64)
        gt = batch["joints_world"][:, -1].to("cpu", torch.float64)
        chunks.append(
            (
                world,
                gt,
                list(batch["sequence"]),
                list(batch["action"]),
                batch["frames"][:, -1].cpu(),
            )
        )
    if gather and is_distributed():
        parts = gather_objects(chunks)
        if parts is None:
            return None
        chunks = [c for p in parts for c in p]
    ev = Evaluator(jointset, fps=fps)
    for world, gt, seqs, acts, frames in chunks:
        ev.update(
            world[:, None], gt[:, None], sequence=seqs, action=acts, frame_index=frames[:, None]
        )
    return ev.compute()


def load_model(checkpoint: str | Path, device: torch.device | str = "cpu") -> tuple[PoseModel, Any]:
    """``(model in eval mode, TrainConfig)`` rebuilt from a checkpoint (weights-only load)."""
    blob = load_checkpoint(checkpoint, map_location=device)
    cfg = from_dict(checkpoint_config(blob))
    model = build_model(cfg.model).to(device)
    model.load_state_dict(blob["model"])
    return model.eval(), cfg


def evaluate_checkpoint(
    checkpoint: str | Path,
    split: Literal["test", "val", "train"] = "test",
    *,
    device: torch.device | str = "cpu",
    progress: bool = False,
) -> EvaluationResult:
    """Evaluates a checkpoint on a split of its own data config (test: the test actors)."""
    model, cfg = load_model(checkpoint, device)
    return evaluate_split(model, cfg, split, device=device, progress=progress)


def evaluate_split(
    model: PoseModel,
    cfg: Any,
    split: Literal["test", "val", "train"] = "test",
    *,
    device: torch.device | str = "cpu",
    progress: bool = False,
) -> EvaluationResult:
    """Evaluates ``model`` on a split of ``cfg.data`` (a :class:`TrainConfig`; test: the test
    actors), e.g. the pair :func:`load_model` returns."""
    train_s, val_s, test_s = split_sequences(cfg.data)
    seqs = {"train": train_s, "val": val_s, "test": test_s}[split]
    if not seqs:
        raise ValueError(f"split: the {split!r} split of {cfg.data.root} is empty")
    ds = build_dataset(cfg.data, seqs, **model_needs(model))
    loader = make_loader(ds, ResumableSampler(len(ds), shuffle=False), cfg.optim.eval_batch_size)
    res = evaluate(
        model,
        loader,
        device=device,
        jointset=jointset_name(cfg.data.joints),
        fps=cfg.data.fps,
        progress=progress,
    )
    assert res is not None
    return res
