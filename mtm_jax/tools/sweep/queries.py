"""The queries of a sweep run: its demos and the new start/goal pairs drawn for them.

A run has ``n_shapes x n_demos x n_queries`` queries, in that order (shape, demo, query).
The config's blocks load and draw them (:mod:`mtm_jax.tools.config.dataset`,
:mod:`mtm_jax.tools.config.queries`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mtm_jax.tools.config import RunSpec, Where


class QuerySet(NamedTuple):
    """All queries of one run, ordered shape, demo, query.

    Attributes:
        shapes: ``n_shapes`` names.
        demo_ids: ``(n_shapes, n_demos)`` int, each demo's index in its dataset.
        demos: ``(n_shapes, n_demos, T, D)`` float64.
        times: ``(n_shapes, n_demos, T)`` float64 time stamps (sample index if unknown).
        starts, goals: ``(n_shapes, n_demos, n_queries, D)`` float64.
        unit: the data's unit (``"mm"`` for LASA, ``""`` if unknown), for axis labels.
    """

    shapes: tuple[str, ...]
    demo_ids: np.ndarray
    demos: np.ndarray
    times: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    unit: str = ""

    @property
    def n_queries(self) -> int:
        return int(np.prod(self.starts.shape[:3]))

    def flat(self):
        """``(group (Q,), starts (Q, D), goals (Q, D))``: group = shape * n_demos + demo."""
        s, d, q, dim = self.starts.shape
        group = np.repeat(np.arange(s * d), q)
        return group, self.starts.reshape(-1, dim), self.goals.reshape(-1, dim)

    def name(self, group: int) -> str:
        """``shape NAME demo I`` of a group (``shape * n_demos + demo``)."""
        s, d = divmod(int(group), self.demo_ids.shape[1])
        return f"shape {self.shapes[s]} demo {int(self.demo_ids[s, d])}"


def load_demos(run: RunSpec, file: str):
    """``(shapes, demo_ids (S, N), demos (S, N, T, D), times (S, N, T))`` of a run."""
    d = run.dataset.load(Where(file, "dataset"))
    return d.shapes, d.ids, d.demos, d.times


def build_queries(run: RunSpec, file: str) -> QuerySet:
    """Load a run's demos and draw its queries (deterministic; see the ``draw`` of the
    run's ``queries`` model)."""
    d = run.dataset.load(Where(file, "dataset"))
    starts, goals = run.queries.draw(d, Where(file, "queries"))
    return QuerySet(d.shapes, d.ids, d.demos, d.times, starts, goals, d.unit)


__all__ = ["QuerySet", "build_queries", "load_demos"]
