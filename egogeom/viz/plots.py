"""Error plots like the paper's Fig. "errors": per-joint box plots and per-body-part histograms.

matplotlib is an optional extra (``pip install -e ".[viz]"``), imported only when a plot is made.
Every function draws into ``ax`` when given (else a new figure) and returns the ``Figure`` (the
``SubFigure`` when ``ax`` lives in one).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from egogeom.skeleton import MO2CAP2, JointSet, get_joint_set

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure, SubFigure

__all__ = ["joint_error_boxplot", "part_error_histogram"]


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise ImportError('egogeom.viz needs matplotlib: pip install -e ".[viz]"') from err
    return plt


def _errors(errors: Any, jointset: JointSet) -> np.ndarray:
    """Per-frame joint errors in mm as ``(N, J)`` numpy (from tensors, arrays, EvaluationResult)."""
    if hasattr(errors, "errors") and hasattr(errors, "joint_names"):
        if errors.errors is None:
            raise ValueError(
                "errors: the EvaluationResult holds no per-frame errors (keep_errors=False)"
            )
        errors = errors.errors
    if hasattr(errors, "detach"):
        errors = errors.detach().cpu().numpy()
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim < 2 or e.shape[-1] != len(jointset):
        raise ValueError(f"errors: expected shape (..., {len(jointset)}) in mm, got {e.shape}")
    e = e.reshape(-1, len(jointset))
    if not np.isfinite(e).all():
        raise ValueError("errors: contains NaN or infinite values")
    return e


def _axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure | SubFigure, Axes]:
    plt = _pyplot()
    if ax is None:
        fig, ax = plt.subplots(figsize=figsize, constrained_layout=True)
        return fig, ax
    return ax.figure, ax


def joint_error_boxplot(
    errors: Any,
    jointset: JointSet | str = MO2CAP2,
    *,
    merge_left_right: bool = True,
    ax: Axes | None = None,
    title: str | None = "Per-joint error",
    showfliers: bool = False,
) -> Figure | SubFigure:
    """Box plot of per-joint errors (mm), left and right joints merged into one box by default.

    Args:
        errors: ``(N, J)`` errors in mm (tensor/array), or an ``EvaluationResult``.
        jointset: the joints of the columns.
        merge_left_right: one box per joint kind ("ForeArm") instead of per joint.
        ax: axes to draw into.
        showfliers: draw outliers beyond the whiskers.
    """
    js = get_joint_set(jointset)
    e = _errors(errors, js)
    if merge_left_right:
        labels = list(js.merged)
        data = [e[:, list(ix)].ravel() for ix in js.merged.values()]
    else:
        labels = list(js.names)
        data = [e[:, j] for j in range(len(js))]
    fig, ax = _axes(ax, (max(6.0, 0.6 * len(labels)), 4.0))
    ax.boxplot(data, showmeans=True, showfliers=showfliers)
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=45, ha="right")
    ax.set_ylabel("error (mm)")
    if title:
        ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    return fig


def part_error_histogram(
    errors: Any | Mapping[str, Any],
    jointset: JointSet | str = MO2CAP2,
    *,
    parts: Sequence[str] = ("upper", "lower"),
    bins: int | Sequence[float] = 50,
    max_error: float | None = None,
    ax: Axes | None = None,
    title: str | None = "Error distribution by body part",
) -> Figure | SubFigure:
    """Histograms (densities) of joint errors per body part, overlaid; several methods/stages
    may be compared by passing ``{"stage name": errors, ...}``.

    Args:
        errors: ``(N, J)`` errors in mm, an ``EvaluationResult``, or a mapping name -> either.
        parts: body-part groups of the joint set (``"upper"``, ``"lower"``).
        bins: number of bins or bin edges (mm).
        max_error: clip the x range (mm); default the 99th percentile.
    """
    js = get_joint_set(jointset)
    series = dict(errors) if isinstance(errors, Mapping) else {"": errors}
    arrays = {k: _errors(v, js) for k, v in series.items()}
    for p in parts:
        if p not in ("upper", "lower"):
            raise ValueError(f"parts: expected 'upper' or 'lower', got {p!r}")
    hi = (
        max_error
        if max_error is not None
        else float(max(np.percentile(a, 99) for a in arrays.values()))
    )
    edges = (
        np.linspace(0.0, max(hi, 1e-9), bins + 1)
        if isinstance(bins, int)
        else np.asarray(bins, dtype=float)
    )
    fig, ax = _axes(ax, (6.0, 4.0))
    for name, e in arrays.items():
        for part in parts:
            values = e[:, list(getattr(js, part))].ravel()
            label = f"{name} {part} limbs".strip() if name else f"{part} limbs"
            ax.hist(
                np.clip(values, edges[0], edges[-1]),
                bins=edges.tolist(),
                density=True,
                histtype="step",
                label=label,
            )
    ax.set_xlabel("error (mm)")
    ax.set_ylabel("density")
    ax.legend()
    if title:
        ax.set_title(title)
    return fig
