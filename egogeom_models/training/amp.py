"""Mixed precision and the optimizer step of the training loop (``TrainConfig.precision``).

* ``"32"``: no autocast, no loss scaling: the float32 loop, bit for bit.
* ``"bf16-mixed"``: the forward runs under ``torch.autocast(dtype=torch.bfloat16)``. bfloat16
  has float32's exponent range, so gradients need no scaling.
* ``"16-mixed"``: autocast in float16 and a ``torch.amp.GradScaler``: the loss is multiplied by
  the scale before ``backward`` (small float16 gradients would flush to zero), the gradients
  are unscaled before clipping, and a step whose gradients hold inf/NaN is skipped by the
  scaler, which then lowers the scale (``backoff_factor`` 0.5). The LR schedule steps only
  with the optimizer steps taken: torch's schedulers count optimizer steps (stepping one
  without ``optimizer.step()`` skips a value of the schedule), so a skipped step holds it.

Only the forward runs under autocast; the loss then runs in float32 on the outputs cast up
(:func:`float32_outputs`), and the models run their geometry outside autocast
(:mod:`egogeom_models.nn.precision`, ``PoseModel.amp_safe``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Mapping
from typing import Any

import torch
from torch import Tensor, nn

__all__ = [
    "AUTOCAST_DTYPES",
    "check_precision",
    "autocast_context",
    "grad_scaler",
    "float32_outputs",
    "optimizer_step",
]

#: The autocast dtype of each mixed precision.
AUTOCAST_DTYPES = {"16-mixed": torch.float16, "bf16-mixed": torch.bfloat16}


def check_precision(precision: str, device: torch.device, model: nn.Module) -> None:
    """Raises ``ValueError`` when ``precision`` cannot run on ``device`` or for ``model``."""
    if precision == "32":
        return
    if precision not in AUTOCAST_DTYPES:
        raise ValueError(f"precision: expected '32', '16-mixed' or 'bf16-mixed', got {precision!r}")
    if not torch.amp.is_autocast_available(device.type):
        raise ValueError(f"precision: {precision!r} needs autocast, which {device} lacks")
    if precision == "bf16-mixed" and device.type == "cuda" and not torch.cuda.is_bf16_supported():
        raise ValueError(f"precision: {device} does not support bfloat16; use '16-mixed'")
    if not getattr(model, "amp_safe", False):
        raise ValueError(
            f"precision: {type(model).__name__} does not declare amp_safe (its geometry may "
            "run in reduced precision under autocast); train it with precision '32'"
        )


def autocast_context(
    precision: str, device: torch.device
) -> contextlib.AbstractContextManager[Any]:
    """``torch.autocast`` on ``device`` in the precision's dtype (``"32"``: a no-op)."""
    if precision == "32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=AUTOCAST_DTYPES[precision])


def grad_scaler(precision: str, device: torch.device) -> torch.amp.GradScaler:
    """A GradScaler, enabled for ``"16-mixed"`` only (disabled, every call is a pass-through)."""
    return torch.amp.GradScaler(device.type, enabled=precision == "16-mixed")


def float32_outputs(out: Mapping[str, Any]) -> dict[str, Any]:
    """``out`` with its float16/bfloat16 tensors cast to float32 (the loss runs in float32)."""
    half = (torch.float16, torch.bfloat16)
    return {
        k: v.float() if isinstance(v, Tensor) and v.dtype in half else v for k, v in out.items()
    }


def optimizer_step(
    loss: Tensor,
    params: Iterable[nn.Parameter],
    optimizer: torch.optim.Optimizer,
    scaler: torch.amp.GradScaler,
    grad_clip: float | None,
) -> tuple[Tensor, bool]:
    """Backward and one optimizer step: ``(gradient norm before clipping, whether the optimizer
    stepped)``.

    The norm is the L2 norm of all gradients together, unscaled (inf/NaN on a step the
    scaler skips). A skipped step is read off the scale: torch lowers it exactly when the
    step found inf/NaN gradients, and only raises it after ``growth_interval`` clean steps.
    """
    params = list(params)
    optimizer.zero_grad(set_to_none=True)
    scaler.scale(loss).backward()
    scaler.unscale_(optimizer)  # a no-op when the scaler is disabled
    if grad_clip is not None:
        norm = torch.nn.utils.clip_grad_norm_(params, grad_clip)
    else:
        norm = torch.nn.utils.get_total_norm([p.grad for p in params if p.grad is not None])
    before = scaler.get_scale() if scaler.is_enabled() else None
    scaler.step(optimizer)
    scaler.update()
    stepped = before is None or scaler.get_scale() >= before
    return norm, stepped
