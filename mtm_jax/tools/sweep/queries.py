"""The queries of a sweep run: its demos and the new start/goal pairs drawn for them.

A run has ``n_shapes x n_demos x n_queries`` queries, in that order (shape, demo, query).
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mtm_jax import data
from mtm_jax.tools.config import (
    ConfigError,
    ExplicitQueries,
    FileDataset,
    GridQueries,
    LasaDataset,
    RandomQueries,
    RunSpec,
    SineDataset,
)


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


def load_demos(run: RunSpec, file: str):
    """``(shapes, demo_ids (S, N), demos (S, N, T, D), times (S, N, T))`` of a run."""
    ds = run.dataset
    if isinstance(ds, LasaDataset):
        loaded = [data.load_lasa(s, ds.resample) for s in ds.shapes]
        idx = np.asarray(ds.demos)
        demos = np.stack([d.positions[idx] for d in loaded])
        times = np.stack([d.times[idx] for d in loaded])
        ids = np.broadcast_to(idx, (len(ds.shapes), idx.size)).copy()
        return tuple(ds.shapes), ids, demos, times
    if isinstance(ds, SineDataset):
        demo = data.sine_demo(ds.samples, ds.periods, ds.amplitude)
        t = np.arange(ds.samples, dtype=np.float64)
        return ("sine",), np.zeros((1, 1), int), demo[None, None], t[None, None]
    assert isinstance(ds, FileDataset)
    arrays, names = [], []
    for i, path in enumerate(ds.files):
        try:
            arr = data.load_demo_file(path)
        except (OSError, ValueError) as exc:
            raise ConfigError(file, f"dataset.files[{i}]", f"expected a readable demo file: {exc}") from None
        if ds.resample is not None:
            arr = data.resample(arr, ds.resample)
        name = Path(path).stem
        if name in names:
            raise ConfigError(file, f"dataset.files[{i}]", f"expected file names (stems) that differ; {name!r} is twice")
        arrays.append(arr)
        names.append(name)
    shapes = {a.shape for a in arrays}
    if len(shapes) > 1:
        listing = ", ".join(f"{n}: {a.shape}" for n, a in zip(names, arrays))
        raise ConfigError(
            file, "dataset.files",
            f"expected demos of one shape (T, D) (set dataset.resample to a common T); got {listing}",
        )
    demos = np.stack(arrays)[:, None]
    t = np.arange(demos.shape[2], dtype=np.float64)
    times = np.broadcast_to(t, demos.shape[:3]).copy()
    return tuple(names), np.zeros((len(names), 1), int), demos, times


def per_dim(value, dim: int, file: str, key: str) -> np.ndarray:
    """``value`` (a number or one per dimension) as a ``(dim,)`` array."""
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if arr.size == 1:
        return np.full(dim, arr[0])
    if arr.size != dim:
        raise ConfigError(file, key, f"expected a number or a list of {dim} numbers (D = {dim}), got {list(value)}")
    return arr


def build_queries(run: RunSpec, file: str) -> QuerySet:
    """Load a run's demos and draw its queries (deterministic: the random kind seeds one
    generator per (seed, shape name, demo index), so a subset of shapes or demos draws the
    same queries as the full set)."""
    shapes, ids, demos, times = load_demos(run, file)
    n_s, n_d, _, dim = demos.shape
    q = run.queries
    first, last = demos[:, :, 0, :], demos[:, :, -1, :]
    if isinstance(q, RandomQueries):
        r_s = per_dim(q.start_offset, dim, file, "queries.start_offset")
        r_g = per_dim(q.goal_offset, dim, file, "queries.goal_offset")
        u = np.empty((n_s, n_d, q.count, 2, dim))
        for i, name in enumerate(shapes):
            for j in range(n_d):
                rng = np.random.default_rng([q.seed, zlib.crc32(name.encode()), int(ids[i, j])])
                u[i, j] = rng.uniform(-1.0, 1.0, size=(q.count, 2, dim))
        starts = first[:, :, None, :] + u[:, :, :, 0, :] * r_s
        goals = last[:, :, None, :] + u[:, :, :, 1, :] * r_g
    elif isinstance(q, GridQueries):
        r_s = per_dim(q.start_offset, dim, file, "queries.start_offset")
        r_g = per_dim(q.goal_offset, dim, file, "queries.goal_offset")
        off_s, off_g = _grid(r_s, q.points), _grid(r_g, q.points)
        s_idx, g_idx = np.meshgrid(np.arange(len(off_s)), np.arange(len(off_g)), indexing="ij")
        starts = first[:, :, None, :] + off_s[s_idx.ravel()]
        goals = last[:, :, None, :] + off_g[g_idx.ravel()]
    else:
        assert isinstance(q, ExplicitQueries)
        pts_s, pts_g = np.asarray(q.starts, np.float64), np.asarray(q.goals, np.float64)
        if pts_s.shape[1] != dim:
            raise ConfigError(file, "queries.starts", f"expected points of D = {dim} numbers (the demos' dimension), got {pts_s.shape[1]}")
        starts = np.broadcast_to(pts_s, (n_s, n_d) + pts_s.shape).copy()
        goals = np.broadcast_to(pts_g, (n_s, n_d) + pts_g.shape).copy()
    return QuerySet(shapes, ids, demos, times, starts, goals, run.dataset.unit)


def _grid(half_width: np.ndarray, points: int) -> np.ndarray:
    # One point is the centre (np.linspace(-r, r, 1) would be -r).
    axes = [np.linspace(-r, r, points) if r > 0 and points > 1 else np.zeros(1)
            for r in half_width]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


__all__ = ["QuerySet", "build_queries", "load_demos", "per_dim"]
