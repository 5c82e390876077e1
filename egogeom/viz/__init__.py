"""Plots (optional extra ``viz``: ``pip install -e ".[viz]"``); matplotlib is imported lazily."""

from egogeom.viz.plots import joint_error_boxplot, part_error_histogram

__all__ = ["joint_error_boxplot", "part_error_histogram"]
