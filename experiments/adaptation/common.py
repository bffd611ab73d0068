"""What both adaptation experiments share: the LASA queries, percentiles, figure panels."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mtm_jax.tools.report import pyplot

if TYPE_CHECKING:
    from experiments.adaptation.config import AdaptConfig


def lasa_queries(cfg: AdaptConfig, rng: np.random.Generator):
    """``(demos, dts, starts, goals, shape_index)``: ``count`` queries per shape."""
    demos, dts = [], []
    for shape in cfg.data.shapes:
        data = cfg.data.lasa(shape)
        demos.append(data.positions[cfg.data.demo])
        dts.append(data.times[cfg.data.demo, 1] - data.times[cfg.data.demo, 0])
    reps = np.repeat(np.arange(len(cfg.data.shapes)), cfg.queries.count)
    demos = np.stack(demos)[reps]
    starts, goals = cfg.queries.draw(rng, demos[:, 0], demos[:, -1])
    return demos, np.asarray(dts)[reps], starts, goals, reps


def percentiles(a) -> dict:
    """p10, p50, p90, p99 and max of the finite values of ``a`` (empty if none)."""
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {}
    return {f"p{p}": float(np.percentile(a, p)) for p in (10, 50, 90, 99)} | {
        "max": float(a.max())}


def panels(n):
    """``(plt, figure, axes)``: ``n`` panels in rows of at most 3."""
    plt = pyplot()
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return plt, fig, axes.flat


def label_axes(fig, unit: str = "mm") -> None:
    """``x (mm)`` under the bottom panel of each column, ``y (mm)`` left of each row."""
    shown = [ax for ax in fig.axes if ax.get_visible()]
    for ax in shown:
        spec = ax.get_subplotspec()
        below = [o for o in shown if o.get_subplotspec().colspan.start == spec.colspan.start
                 and o.get_subplotspec().rowspan.start > spec.rowspan.start]
        if not below:
            ax.set_xlabel(f"x ({unit})", fontsize=8)
        if spec.colspan.start == 0:
            ax.set_ylabel(f"y ({unit})", fontsize=8)


__all__ = ["label_axes", "lasa_queries", "panels", "percentiles"]
