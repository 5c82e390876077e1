"""Plots draw what they are given and name the extra when matplotlib is missing."""

import sys

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
import torch

from egogeom.metrics import Evaluator
from egogeom.skeleton import MO2CAP2
from egogeom.viz import joint_error_boxplot, part_error_histogram


def errors(n=200, seed=0):
    rng = np.random.default_rng(seed)
    return np.abs(rng.normal(50, 20, size=(n, 15)))


def test_boxplot_merged_and_separate():
    e = errors()
    fig = joint_error_boxplot(e)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels == list(MO2CAP2.merged)
    # a horizontal line at the median of column 0 ("Neck" box)
    med_lines = [
        l for l in ax.lines if len(l.get_xdata()) == 2 and l.get_xdata()[0] != l.get_xdata()[1]
    ]
    assert any(np.isclose(l.get_ydata()[0], np.median(e[:, 0])) for l in med_lines)
    fig2 = joint_error_boxplot(torch.tensor(e), merge_left_right=False)
    assert len(fig2.axes[0].get_xticklabels()) == 15


def test_histogram_from_result_and_mapping():
    ev = Evaluator()
    g = torch.rand(1, 20, 15, 3)
    ev.update(g + 0.05, g, sequence="s", action="a", frame_index=0)
    res = ev.compute()
    fig = part_error_histogram(res)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["upper limbs", "lower limbs"]
    fig = part_error_histogram({"backbone": errors(seed=1), "STF": errors(seed=2)}, bins=20)
    assert len(fig.axes[0].patches) == 4


def test_plot_errors():
    with pytest.raises(ValueError, match=r"errors: expected shape \(\.\.\., 15\)"):
        joint_error_boxplot(np.zeros((10, 14)))
    with pytest.raises(ValueError, match="parts"):
        part_error_histogram(errors(), parts=("arms",))


def test_missing_matplotlib_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    with pytest.raises(ImportError, match=r'pip install -e "\.\[viz\]"'):
        joint_error_boxplot(errors())
