"""The plain MLP of the refiners: Linear-ReLU(-Dropout) blocks and a final Linear."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["mlp", "mlp_dtype"]


def mlp(
    n_in: int, hidden: Sequence[int], n_out: int, dropout: float = 0.0, zero_last: bool = False
) -> nn.Sequential:
    """``(..., n_in) -> (..., n_out)``: ``Linear -> ReLU [-> Dropout]`` per ``hidden`` width, then
    a ``Linear`` to ``n_out``.

    ``zero_last`` zero-initializes the last layer, so that a residual head starts as the
    identity of what it corrects (the refiners add its output to their input).
    """
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(n_in, h), nn.ReLU(inplace=True)]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        n_in = h
    last = nn.Linear(n_in, n_out)
    if zero_last:
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
    return nn.Sequential(*layers, last)


def mlp_dtype(net: nn.Sequential) -> torch.dtype:
    """The parameter dtype of an :func:`mlp`: its first layer's (a ``Linear``) weight dtype."""
    first = net[0]
    if not isinstance(first, nn.Linear):
        raise TypeError(f"mlp_dtype: expected a Linear first layer, got {type(first).__name__}")
    return first.weight.dtype
