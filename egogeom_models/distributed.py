"""Distributed training helpers: init from the ``torchrun`` environment, DDP wrapping,
SyncBatchNorm conversion, rank-0 duties, barriers and metric all-reduce.

``torchrun --nproc_per_node N`` sets ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR`` and
``MASTER_PORT``; :func:`init_distributed` reads them and joins the process group with NCCL on
GPUs and gloo on CPU. Without them everything runs as one process (world size 1) and every
helper here is a no-op.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar, cast

import torch
import torch.distributed as dist
from torch import nn

if TYPE_CHECKING:
    from torch.nn.parallel import DistributedDataParallel

_M = TypeVar("_M", bound=nn.Module)

__all__ = [
    "DistInfo",
    "init_distributed",
    "is_distributed",
    "is_main",
    "barrier",
    "all_reduce_mean",
    "broadcast_object",
    "gather_objects",
    "wrap_ddp",
    "use_sync_batchnorm",
    "convert_sync_batchnorm",
    "unwrap",
    "cleanup",
]


@dataclass(frozen=True)
class DistInfo:
    """This process's place in the job."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")
    backend: str | None = None

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def _resolve_device(device: str, local_rank: int) -> torch.device:
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    dev = torch.device(device)
    if dev.type == "cuda" and dev.index is None:
        dev = torch.device("cuda", local_rank % max(torch.cuda.device_count(), 1))
    return dev


def init_distributed(device: str = "auto", backend: str | None = None) -> DistInfo:
    """Joins the ``torchrun`` process group if the environment names one.

    Args:
        device: ``"auto"`` (CUDA if available), ``"cpu"``, ``"cuda"`` or ``"cuda:<i>"``; under
            torchrun a bare ``"cuda"`` becomes ``cuda:<LOCAL_RANK>``.
        backend: default NCCL for CUDA, gloo for CPU.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    dev = _resolve_device(device, local)
    if world <= 1:
        return DistInfo(0, 1, 0, dev, None)
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    backend = backend or ("nccl" if dev.type == "cuda" else "gloo")
    if not dist.is_initialized():
        dist.init_process_group(backend=backend, rank=rank, world_size=world)
    return DistInfo(rank, world, local, dev, backend)


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def is_main() -> bool:
    """Rank 0 (or no process group): the process that logs, checkpoints and writes caches."""
    return not is_distributed() or dist.get_rank() == 0


def barrier() -> None:
    if is_distributed():
        dist.barrier()


def all_reduce_mean(
    values: Mapping[str, float], device: torch.device | str = "cpu"
) -> dict[str, float]:
    """Means of scalars over ranks (identity on one process)."""
    if not is_distributed() or not values:
        return dict(values)
    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    t /= dist.get_world_size()
    return dict(zip(keys, t.tolist(), strict=True))


def broadcast_object(obj: Any, src: int = 0) -> Any:
    """``obj`` of rank ``src`` on every rank."""
    if not is_distributed():
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=src)
    return box[0]


def gather_objects(obj: Any) -> list[Any] | None:
    """Every rank's ``obj`` on rank 0 (list by rank), ``None`` elsewhere."""
    if not is_distributed():
        return [obj]
    out: list[Any] | None = [None] * dist.get_world_size() if dist.get_rank() == 0 else None
    dist.gather_object(obj, out, dst=0)
    return out


def wrap_ddp(
    model: _M, info: DistInfo, *, find_unused_parameters: bool = False
) -> _M | DistributedDataParallel:
    """``DistributedDataParallel(model)`` when the job has several processes, else ``model``.

    The model must already be on ``info.device``; DDP broadcasts rank 0's weights at wrap time,
    so every rank starts from the same weights.
    """
    if info.world_size <= 1:
        return model
    from torch.nn.parallel import DistributedDataParallel as DDP

    # device_ids=None: the loop moves batches itself (cameras and name lists included), so DDP
    # must not scatter the batch dict.
    return DDP(model, device_ids=None, find_unused_parameters=find_unused_parameters)


def use_sync_batchnorm(world_size: int, device: torch.device, enabled: bool = True) -> bool:
    """Whether a run converts its BatchNorm layers to ``nn.SyncBatchNorm``: when asked, with
    several processes, on CUDA. Never on CPU (gloo): SyncBatchNorm's forward does not run
    there, and one process has nothing to synchronize."""
    return bool(enabled) and world_size > 1 and device.type == "cuda"


def convert_sync_batchnorm(model: _M, info: DistInfo, enabled: bool = True) -> _M:
    """``model`` with its BatchNorm layers made ``nn.SyncBatchNorm`` (statistics over the global
    batch) when :func:`use_sync_batchnorm` says so, else ``model`` unchanged.

    The conversion keeps the parameters and buffers (the same tensors) and their state-dict
    keys, so checkpoints load into the plain model. Call it before :func:`wrap_ddp` and before
    building the optimizer.
    """
    if not use_sync_batchnorm(info.world_size, info.device, enabled):
        return model
    # the children are replaced in place; a new object only when ``model`` is a BatchNorm
    return cast(_M, nn.SyncBatchNorm.convert_sync_batchnorm(model))


def unwrap(model: nn.Module) -> nn.Module:
    """The module inside a DDP wrapper (or the model itself)."""
    return (
        model.module
        if hasattr(model, "module") and isinstance(model, nn.parallel.DistributedDataParallel)
        else model
    )


def cleanup() -> None:
    """Leaves the process group (safe to call when there is none)."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()
