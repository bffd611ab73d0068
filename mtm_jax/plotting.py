"""Figures of sweeps in the style of the paper's Fig. 5 (and Fig. 2 for 1-D demos).

Demos are drawn in blue, their reproductions for new start/goal pairs in red; circles mark
starts and stars mark goals (blue for the demo's, red for the new ones). 2-D data is drawn
in the plane; other dimensions as x_d over the sample index, with finite bounds as black
crosses (as in Fig. 2). matplotlib runs with the non-interactive Agg backend.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mtm_jax.atomic import write_atomic

DEMO_COLOR = "tab:blue"
REPRO_COLOR = "tab:red"


class ShapePanel(NamedTuple):
    """What one panel shows.

    Attributes:
        name: the shape's name (the panel's title).
        demos: ``(n_demos, T, D)``.
        x: ``(n_demos, k, T, D)`` reproductions, ``k`` per demo (may be 0).
        starts, goals: ``(n_demos, k, D)`` the requested endpoints.
        bounds: ``None`` or ``(lower, upper)``, each ``(n_demos, k, T, D)`` (drawn for
            ``D != 2`` only).
    """

    name: str
    demos: np.ndarray
    x: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    bounds: tuple[np.ndarray, np.ndarray] | None = None


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _draw_plane(ax, p: ShapePanel, demos=None, show_repro: bool = True) -> None:
    """Demos ``demos`` (indices; default all) in blue, with their reproductions in red."""
    demos = range(len(p.demos)) if demos is None else demos
    for i in demos:
        demo = p.demos[i]
        ax.plot(demo[:, 0], demo[:, 1], color=DEMO_COLOR, lw=1.4, zorder=2)
        ax.plot(*demo[0], "o", mfc="none", mec=DEMO_COLOR, ms=5, zorder=3)
        ax.plot(*demo[-1], "*", color=DEMO_COLOR, ms=7, zorder=3)
    if show_repro and p.x.size:
        for traj in p.x[list(demos)].reshape(-1, *p.x.shape[2:]):
            ax.plot(traj[:, 0], traj[:, 1], color=REPRO_COLOR, lw=0.9, alpha=0.9, zorder=1)
        s = p.starts[list(demos)].reshape(-1, 2)
        g = p.goals[list(demos)].reshape(-1, 2)
        ax.plot(s[:, 0], s[:, 1], "o", mfc="none", mec=REPRO_COLOR, ms=4, ls="none", zorder=3)
        ax.plot(g[:, 0], g[:, 1], "*", color=REPRO_COLOR, ms=6, ls="none", zorder=3)
    ax.set_aspect("equal", adjustable="datalim")


def _draw_series(ax, p: ShapePanel, dim: int) -> None:
    t = p.demos.shape[1]
    few = t <= 200  # markers as in Fig. 2 when they stay legible
    samples = np.arange(t)
    for demo in p.demos:
        ax.plot(samples, demo[:, dim], ".-" if few else "-", color=DEMO_COLOR, lw=1.2, ms=4)
    for traj in p.x.reshape(-1, *p.x.shape[2:]):
        ax.plot(samples, traj[:, dim], "*-" if few else "-", color=REPRO_COLOR, lw=0.9, ms=4)
    if p.bounds is not None:
        for bound in p.bounds:
            b = bound.reshape(-1, *bound.shape[2:])[:, :, dim]
            for row in b:
                finite = np.isfinite(row)
                ax.plot(samples[finite], row[finite], "x" if few else "-", color="k",
                        ms=4, lw=0.8)
    ax.set_xlabel("sample t")
    ax.set_ylabel(f"x[{dim}]")


def _save(fig, path: Path) -> Path:
    try:
        return write_atomic(path, lambda f: fig.savefig(f, format="png", dpi=110))
    finally:
        _pyplot().close(fig)


def save_shape_figure(panel: ShapePanel, path) -> Path:
    """One shape, as in Fig. 5: all its demos (a), then each demo (blue) with its
    reproductions (red); for ``D != 2`` one row per dimension over the sample index.
    Written atomically as PNG."""
    plt = _pyplot()
    path = Path(path)
    dim = panel.demos.shape[-1]
    if dim == 2:
        n = len(panel.demos) + 1
        cols = min(n, 4)
        rows = math.ceil(n / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 3.2 * rows), squeeze=False)
        axes = axes.ravel()
        _draw_plane(axes[0], panel, show_repro=False)
        axes[0].set_title(f"{panel.name}: all demos", fontsize=10)
        axes[0].tick_params(labelsize=8)
        for i in range(len(panel.demos)):
            ax = axes[i + 1]
            _draw_plane(ax, panel, demos=[i])
            ax.set_title(f"demo {i} and {panel.x.shape[1]} reproductions", fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
        for ax in axes[n:]:
            ax.axis("off")
        # A fixed layout: tight_layout costs more than drawing the curves.
        fig.subplots_adjust(left=0.05, right=0.98, bottom=0.05, top=0.92, wspace=0.12, hspace=0.2)
        return _save(fig, path)
    else:
        fig, axes = plt.subplots(dim, 1, figsize=(7, 2.8 * dim + 0.6), squeeze=False)
        for d in range(dim):
            _draw_series(axes[d, 0], panel, d)
        axes[0, 0].set_title(f"{panel.name}: demo (blue), reproductions (red), bounds (black)")
    fig.tight_layout()
    return _save(fig, path)


def save_overview(panels: list[ShapePanel], path, title: str = "") -> Path:
    """All shapes of a run in a grid, one panel each: the shape's first demo (blue) with its
    reproductions (red)."""
    plt = _pyplot()
    n = len(panels)
    cols = min(n, 6)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.6 * rows + 0.5), squeeze=False)
    for ax, panel in zip(axes.ravel(), panels):
        if panel.demos.shape[-1] == 2:
            _draw_plane(ax, panel, demos=[0])
        else:
            _draw_series(ax, panel, 0)
        ax.set_title(panel.name, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_xlabel("")
        ax.set_ylabel("")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.9 if rows == 1 else 0.94,
                        wspace=0.08, hspace=0.2)
    return _save(fig, Path(path))
