"""Generalization sweeps: a config's runs, solved in chunks, written as tables, arrays, figures.

For each run of a :class:`~mtm_jax.config.SweepConfig`, :func:`run_sweep`

1. loads the demos and draws the queries (new start/goal pairs, per demo: a run has
   ``n_shapes x n_demos x n_queries`` queries, in that order);
2. solves them with :func:`mtm_jax.morph_batch` in chunks of ``chunk_size`` queries. The
   last chunk is padded (with copies of its last query) so that every call has the same
   shape and the run compiles once. With several local JAX devices each chunk is sharded
   over them along the query axis (a 1-D :class:`jax.sharding.Mesh`), padded to a multiple
   of the device count;
3. writes each finished chunk atomically (a temporary file, then ``os.replace``) with the
   run's hash inside; a rerun with the same configuration and output folder (``--resume``)
   reuses every chunk whose hash matches and solves only the rest, so an interrupted sweep
   completes with the same numbers as an uninterrupted one;
4. assembles the outputs.

Output folder::

    manifest.json                  the sweep hash (guards against mixing two configs)
    chunks/<run>/chunk_00000.npz   per-chunk solver outputs (resume state)
    results.parquet | results.csv  one row per (run, shape, demo, query, dimension)
    trajectories/<run>/<shape>.npz x (n_demos, n_queries, T, D), starts, goals, demos, ...
    figures/<run>/overview.png, figures/<run>/<shape>.png
    summary.json                   config echo, versions, device, wall time, aggregates

An output folder that holds another sweep (or other files) is refused, never overwritten.

Across machines: after ``jax.distributed.initialize()`` (``mtm sweep --distributed``), each
of the ``jax.process_count()`` processes solves the chunks ``k`` with
``k % process_count == process_index`` on its own local devices, into one output folder on
a shared file system; process 0 waits for all chunks and writes the outputs. Otherwise, one
process at a time per output folder.

Table columns: ``run``, one column per swept key (e.g. ``bounds.relative_width``),
``shape``, ``demo`` (index in the dataset), ``query``, ``dim``, ``start``, ``goal`` (the
requested endpoint), ``cost`` (J of eq. (2)), ``start_error`` = ``|x_0 - start|``,
``goal_error`` = ``|x_{T-1} - goal|``, ``max_violation``, ``converged``, ``iterations``,
``kkt_residual`` (from :class:`mtm_jax.MorphResult`), ``bounds_active`` (the unbounded
reproduction violates the bounds in this dimension) and ``samples_on_bound`` (samples of
the solution that lie exactly on a bound, endpoints excluded).
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import time
import zlib
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from mtm_jax import data
from mtm_jax.atomic import write_atomic
from mtm_jax.config import (
    BandBounds,
    BoxBounds,
    ConfigError,
    ExplicitQueries,
    FileDataset,
    GridQueries,
    LasaDataset,
    NoBounds,
    RandomQueries,
    RunSpec,
    SegmentBounds,
    SineDataset,
    SweepConfig,
    load_config,
)

_METRICS = ("cost", "converged", "kkt_residual", "iterations", "max_violation",
            "start_error", "goal_error", "bounds_active", "samples_on_bound")


class QuerySet(NamedTuple):
    """All queries of one run, ordered shape, demo, query.

    Attributes:
        shapes: ``n_shapes`` names.
        demo_ids: ``(n_shapes, n_demos)`` int, each demo's index in its dataset.
        demos: ``(n_shapes, n_demos, T, D)`` float64.
        times: ``(n_shapes, n_demos, T)`` float64 time stamps (sample index if unknown).
        starts, goals: ``(n_shapes, n_demos, n_queries, D)`` float64.
    """

    shapes: tuple[str, ...]
    demo_ids: np.ndarray
    demos: np.ndarray
    times: np.ndarray
    starts: np.ndarray
    goals: np.ndarray

    @property
    def n_queries(self) -> int:
        return int(np.prod(self.starts.shape[:3]))

    def flat(self):
        """``(group (Q,), starts (Q, D), goals (Q, D))``: group = shape * n_demos + demo."""
        s, d, q, dim = self.starts.shape
        group = np.repeat(np.arange(s * d), q)
        return group, self.starts.reshape(-1, dim), self.goals.reshape(-1, dim)


# ----------------------------------------------------------------------------- inputs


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


def _per_dim(value, dim: int, file: str, key: str) -> np.ndarray:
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
        r_s = _per_dim(q.start_offset, dim, file, "queries.start_offset")
        r_g = _per_dim(q.goal_offset, dim, file, "queries.goal_offset")
        u = np.empty((n_s, n_d, q.count, 2, dim))
        for i, name in enumerate(shapes):
            for j in range(n_d):
                rng = np.random.default_rng([q.seed, zlib.crc32(name.encode()), int(ids[i, j])])
                u[i, j] = rng.uniform(-1.0, 1.0, size=(q.count, 2, dim))
        starts = first[:, :, None, :] + u[:, :, :, 0, :] * r_s
        goals = last[:, :, None, :] + u[:, :, :, 1, :] * r_g
    elif isinstance(q, GridQueries):
        r_s = _per_dim(q.start_offset, dim, file, "queries.start_offset")
        r_g = _per_dim(q.goal_offset, dim, file, "queries.goal_offset")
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
    return QuerySet(shapes, ids, demos, times, starts, goals)


def _grid(half_width: np.ndarray, points: int) -> np.ndarray:
    axes = [np.linspace(-r, r, points) if r > 0 else np.zeros(1) for r in half_width]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


def chord_deviation(demos: np.ndarray) -> np.ndarray:
    """``(..., D)``: each demo's largest ``|d_t - chord_t|``, the chord being the straight
    line from its first to its last sample (the scale of ``bounds.relative_width``)."""
    t = demos.shape[-2]
    frac = (np.arange(t) / (t - 1))[:, None]
    chord = demos[..., :1, :] + frac * (demos[..., -1:, :] - demos[..., :1, :])
    return np.max(np.abs(demos - chord), axis=-2)


def build_bounds(run: RunSpec, demos: np.ndarray, starts: np.ndarray, goals: np.ndarray,
                 file: str, deviation: np.ndarray | None = None):
    """Bounds of a batch of queries, ``(lower, upper)`` for :func:`mtm_jax.morph_batch`.

    Args:
        demos: ``(B, T, D)``; starts, goals: ``(B, D)``.
        deviation: ``(B, D)`` :func:`chord_deviation` of ``demos`` if already known.

    Returns:
        ``(None, None)``, ``(D,)`` arrays (box), ``(T, D)`` (segments) or ``(B, T, D)``
        (band); ``-inf`` / ``+inf`` where unbounded.
    """
    b = run.bounds
    _, t, dim = demos.shape
    if isinstance(b, NoBounds):
        return None, None
    if isinstance(b, BoxBounds):
        lo = np.full(dim, -np.inf) if b.lower is None else _per_dim(b.lower, dim, file, "bounds.lower")
        hi = np.full(dim, np.inf) if b.upper is None else _per_dim(b.upper, dim, file, "bounds.upper")
        return lo, hi
    if isinstance(b, SegmentBounds):
        lo, hi = np.full((t, dim), -np.inf), np.full((t, dim), np.inf)
        frac = np.arange(t) / (t - 1)
        for i, seg in enumerate(b.segments):
            inside = (frac >= seg.start) & ((frac < seg.stop) | (seg.stop == 1.0))
            if not inside.any():
                raise ConfigError(
                    file, f"bounds.segments[{i}]",
                    f"expected a segment that contains at least one sample; from {seg.start} to "
                    f"{seg.stop} contains none of the T = {t} samples",
                )
            key = f"bounds.segments[{i}]"
            if seg.lower is not None:
                lo[inside] = _per_dim(seg.lower, dim, file, key + ".lower")
            if seg.upper is not None:
                hi[inside] = _per_dim(seg.upper, dim, file, key + ".upper")
        return lo, hi
    assert isinstance(b, BandBounds)
    frac = (np.arange(t) / (t - 1))[None, :, None]
    line = starts[:, None, :] + frac * (goals - starts)[:, None, :]
    if b.width is not None:
        w = _per_dim(b.width, dim, file, "bounds.width")[None, None, :]
    else:
        dev = chord_deviation(demos) if deviation is None else deviation
        w = b.relative_width * dev[:, None, :]
    return line - w, line + w


def check_feasible(run: RunSpec, qs: QuerySet, file: str) -> None:
    """Every start and goal inside its own bounds (else a :class:`ConfigError` naming the
    first query that is not: the bounds are fixed by the config, not by the solver)."""
    if isinstance(run.bounds, (NoBounds, BandBounds)):
        return
    n_s, n_d, n_q, dim = qs.starts.shape
    lo, hi = build_bounds(run, qs.demos[0, :1], qs.starts[0, 0, :1], qs.goals[0, 0, :1], file)
    lo, hi = np.broadcast_to(lo, (qs.demos.shape[2], dim)), np.broadcast_to(hi, (qs.demos.shape[2], dim))
    for which, pts, k in (("start", qs.starts, 0), ("goal", qs.goals, -1)):
        bad = (pts < lo[k]) | (pts > hi[k])
        if bad.any():
            s, d, q, j = (int(i) for i in np.argwhere(bad)[0])
            sample = 0 if k == 0 else qs.demos.shape[2] - 1
            raise ConfigError(
                file, "bounds",
                f"expected bounds that contain every query's {which}; shape {qs.shapes[s]} demo "
                f"{int(qs.demo_ids[s, d])} query {q}: {which}[{j}] = {pts[s, d, q, j]:.6g} is "
                f"outside [{lo[k, j]:.6g}, {hi[k, j]:.6g}] at sample {sample} "
                f"(widen the bounds or move the queries)",
            )



# ----------------------------------------------------------------------------- solving


class SweepError(ValueError):
    """The output folder cannot take this sweep (it holds another configuration's results,
    or is not a sweep folder, or there is nothing to resume)."""


class _Plan(NamedTuple):
    size: int  # real queries per chunk (the last chunk may have fewer)
    padded: int  # queries per morph_batch call: size rounded up to the device count
    n_chunks: int

    def bounds(self, k: int, n_queries: int) -> tuple[int, int]:
        return k * self.size, min((k + 1) * self.size, n_queries)


def _plan(run: RunSpec, n_queries: int, n_devices: int) -> _Plan:
    size = min(run.chunk_size, n_queries)
    padded = -(-size // n_devices) * n_devices
    return _Plan(size, padded, -(-n_queries // size))


class ChunkSolver:
    """Calls :func:`mtm_jax.morph_batch` on one chunk, sharded over all local devices.

    With one device this is ``morph_batch`` itself. With several (GPUs, or CPU devices from
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N``), the chunk is split into equal
    contiguous parts along the query axis; each part is solved by ``morph_batch`` on its own
    device (the calls are asynchronous, so the devices work at the same time) and the parts
    are joined, without copies, into global arrays with a
    :class:`jax.sharding.NamedSharding` over a 1-D mesh of the devices (axis ``"query"``).
    The queries are independent problems, so the results are those of one device.

    Args:
        solver: a solver name or instance, as for ``morph_batch``.
        devices: the devices to use (default: ``jax.local_devices()``).
    """

    def __init__(self, solver, devices=None):
        import jax
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        from mtm_jax.solvers import resolve_solver

        self.solver = resolve_solver(solver)
        self.devices = list(jax.local_devices() if devices is None else devices)
        self.mesh = Mesh(np.asarray(self.devices), ("query",))
        self.sharding = NamedSharding(self.mesh, PartitionSpec("query"))

    @property
    def n_devices(self) -> int:
        return len(self.devices)

    def __call__(self, demos, starts, goals, lower=None, upper=None):
        """``morph_batch(demos (B, T, D), starts (B, D), goals (B, D), lower, upper)`` with
        ``B`` a multiple of :attr:`n_devices` and bounds ``None``, ``(D,)``, ``(T, D)`` or
        ``(B, T, D)``. Returns the (asynchronous) MorphResult, sharded along ``B``."""
        import jax

        import mtm_jax

        if self.n_devices == 1:
            return mtm_jax.morph_batch(demos, starts, goals, lower, upper, solver=self.solver)
        b = len(starts)
        if b % self.n_devices:
            raise ValueError(f"starts: B = {b} is not a multiple of {self.n_devices} devices")
        per = b // self.n_devices

        def part(a, sl):
            return a[sl] if a is not None and np.ndim(a) == 3 else a

        parts = []
        for i, device in enumerate(self.devices):
            sl = slice(i * per, (i + 1) * per)
            with jax.default_device(device):
                parts.append(mtm_jax.morph_batch(
                    demos[sl], starts[sl], goals[sl], part(lower, sl), part(upper, sl),
                    solver=self.solver, device_arrays=True))
        with jax.enable_x64(True):
            fields = [
                jax.make_array_from_single_device_arrays(
                    (b,) + shards[0].shape[1:], self.sharding, list(shards))
                for shards in zip(*parts)
            ]
        return type(parts[0])(*fields)


def _dispatch(run, qs_flat, idx, chunk_solver, file):
    """Start one padded chunk (asynchronously): the inputs and the pending results."""
    demos_all, deviation, group, starts, goals = qs_flat
    demos, s, g = demos_all[group[idx]], starts[idx], goals[idx]
    lo, hi = build_bounds(run, demos, s, g, file, deviation[group[idx]])
    res = chunk_solver(demos, s, g, lo, hi)
    ref = None if lo is None else chunk_solver(demos, s, g)
    return demos, s, g, lo, hi, res, ref


def _metrics(pending, n_real: int) -> dict[str, np.ndarray]:
    """Per-query metrics of a finished chunk (the first ``n_real`` rows), plus ``x``."""
    demos, s, g, lo, hi, res, ref = pending
    x_pad = np.asarray(res.x)
    x = x_pad[:n_real]
    out = {
        "x": x,
        "cost": np.asarray(res.cost)[:n_real],
        "converged": np.asarray(res.converged)[:n_real],
        "kkt_residual": np.asarray(res.kkt_residual)[:n_real],
        "iterations": np.asarray(res.iterations)[:n_real],
        "max_violation": np.asarray(res.max_violation)[:n_real],
        "start_error": np.abs(x[:, 0] - s[:n_real]),
        "goal_error": np.abs(x[:, -1] - g[:n_real]),
    }
    if lo is None:
        out["bounds_active"] = np.zeros(out["cost"].shape, bool)
        out["samples_on_bound"] = np.zeros(out["cost"].shape, np.int64)
    else:
        lo_b = np.broadcast_to(lo, x_pad.shape)[:n_real]
        hi_b = np.broadcast_to(hi, x_pad.shape)[:n_real]
        x_ref = np.asarray(ref.x)[:n_real]
        out["bounds_active"] = np.any((x_ref < lo_b) | (x_ref > hi_b), axis=1)
        inner = slice(1, -1)
        on = (x[:, inner] == lo_b[:, inner]) | (x[:, inner] == hi_b[:, inner])
        out["samples_on_bound"] = on.sum(axis=1).astype(np.int64)
    return out


def _write_json(path: Path, obj) -> None:
    text = json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n"
    write_atomic(path, lambda f: f.write(text.encode()))


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def _chunk_path(out: Path, run: str, k: int) -> Path:
    return out / "chunks" / run / f"chunk_{k:05d}.npz"


def _chunk_is_done(path: Path, run_hash: str, k: int, a: int, b: int) -> bool:
    """Whether ``path`` holds chunk ``k`` (queries ``a:b``) of the run with ``run_hash``."""
    if not path.is_file():
        return False
    try:
        with np.load(path, allow_pickle=False) as z:
            return (
                str(z["run_hash"]) == run_hash
                and int(z["index"]) == k
                and (int(z["start"]), int(z["stop"])) == (a, b)
            )
    except Exception:  # noqa: BLE001 - an unreadable chunk is recomputed, never trusted
        return False


def _save_chunk(path: Path, run_hash: str, k: int, a: int, b: int, metrics: dict) -> None:
    arrays = dict(metrics, run_hash=np.asarray(run_hash), index=np.asarray(k),
                  start=np.asarray(a), stop=np.asarray(b))
    write_atomic(path, lambda f: np.savez(f, **arrays))


def _load_chunk(path: Path, keys) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {key: z[key] for key in keys}


# ----------------------------------------------------------------------------- one run


def _file_digests(run: RunSpec) -> dict[str, str]:
    if not isinstance(run.dataset, FileDataset):
        return {}
    return {p: hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in run.dataset.files}


def run_hash(run: RunSpec) -> str:
    """The hash stored beside a run's chunks: its numbers-determining settings, the
    contents of its demo files and the mtm_jax version."""
    import mtm_jax

    return run.hash({"mtm_jax": mtm_jax.__version__, "files": _file_digests(run)})


def _finish_chunk(pending, h, bar) -> None:
    k, a, b, path, work = pending
    _save_chunk(path, h, k, a, b, _metrics(work, b - a))
    bar.update(b - a)


def _assemble_run(run, cfg, out, qs, plan, write_trajectories, fig_spec):
    """Read a run's chunks: ``(per-query metrics (Q, D) each, figure files)``; writes the
    per-shape trajectory files and figures on the way."""
    from mtm_jax import plotting

    paths = [_chunk_path(out, run.name, k) for k in range(plan.n_chunks)]
    parts = [_load_chunk(p, _METRICS) for p in paths]
    per_query = {m: np.concatenate([c[m] for c in parts], axis=0) for m in _METRICS}
    if not (write_trajectories or fig_spec.enabled):
        return per_query, []

    n_s, n_d, n_q, dim = qs.starts.shape
    t = qs.demos.shape[2]
    per_shape = n_d * n_q
    k_show = min(fig_spec.queries_per_demo, n_q)
    cached: dict[int, np.ndarray] = {}
    fig_dir = out / "figures" / run.name
    figures, panels = [], []
    for i, shape in enumerate(qs.shapes):
        a, b = i * per_shape, (i + 1) * per_shape
        x = np.empty((per_shape, t, dim))
        for k in range(a // plan.size, (b - 1) // plan.size + 1):
            if k not in cached:  # shapes are in query order: keep only the latest chunk
                cached = {k: _load_chunk(paths[k], ("x",))["x"]}
            ca, cb = plan.bounds(k, qs.n_queries)
            lo, hi = max(a, ca), min(b, cb)
            x[lo - a:hi - a] = cached[k][lo - ca:hi - ca]
        x = x.reshape(n_d, n_q, t, dim)
        if write_trajectories:
            arrays = {"x": x, "starts": qs.starts[i], "goals": qs.goals[i],
                      "demos": qs.demos[i], "times": qs.times[i],
                      "demo_indices": qs.demo_ids[i]}
            write_atomic(out / "trajectories" / run.name / f"{shape}.npz",
                          lambda f, arrays=arrays: np.savez(f, **arrays))
        if fig_spec.enabled:
            bounds = None
            if dim == 1 and k_show and not isinstance(run.bounds, NoBounds):
                lo_b, hi_b = build_bounds(
                    run, np.repeat(qs.demos[i], k_show, axis=0),
                    qs.starts[i, :, :k_show].reshape(-1, dim),
                    qs.goals[i, :, :k_show].reshape(-1, dim), cfg.file)
                shape4 = (n_d, k_show, t, dim)
                bounds = (np.broadcast_to(lo_b, (n_d * k_show, t, dim)).reshape(shape4),
                          np.broadcast_to(hi_b, (n_d * k_show, t, dim)).reshape(shape4))
            panel = plotting.ShapePanel(shape, qs.demos[i], x[:, :k_show],
                                        qs.starts[i, :, :k_show], qs.goals[i, :, :k_show],
                                        bounds)
            panels.append(panel)
            if fig_spec.per_shape:
                figures.append(plotting.save_shape_figure(panel, fig_dir / f"{shape}.png"))
    if fig_spec.enabled and fig_spec.overview:
        figures.append(plotting.save_overview(panels, fig_dir / "overview.png",
                                              title=f"{cfg.name}: {run.name}"))
    return per_query, [str(f) for f in figures]


def _table_columns(run, qs, per_query) -> dict[str, np.ndarray]:
    n_s, n_d, n_q, dim = qs.starts.shape
    rows = n_s * n_d * n_q * dim
    grid = np.indices((n_s, n_d, n_q, dim)).reshape(4, -1)
    cols: dict[str, np.ndarray] = {"run": np.full(rows, run.name, dtype=object)}
    for key, value in run.params:
        if isinstance(value, (bool, int, float, str)):
            cols[key] = np.full(rows, value, dtype=object if isinstance(value, str) else None)
        else:
            cols[key] = np.full(rows, json.dumps(value), dtype=object)
    cols["shape"] = np.asarray(qs.shapes, dtype=object)[grid[0]]
    cols["demo"] = qs.demo_ids[grid[0], grid[1]].astype(np.int64)
    cols["query"] = grid[2].astype(np.int64)
    cols["dim"] = grid[3].astype(np.int64)
    cols["start"] = qs.starts.reshape(-1)
    cols["goal"] = qs.goals.reshape(-1)
    for m in _METRICS:
        cols[m] = per_query[m].reshape(-1)
    return cols


def _aggregate(per_query: dict, n_queries: int, dim: int) -> dict:
    conv = per_query["converged"]
    endpoint = np.maximum(per_query["start_error"], per_query["goal_error"])
    return {
        "queries": n_queries,
        "dimensions": dim,
        "all_converged": bool(conv.all()),
        "not_converged": int((~conv).sum()),
        "converged_fraction": float(conv.mean()),
        "cost": {"mean": float(per_query["cost"].mean()),
                 "median": float(np.median(per_query["cost"])),
                 "max": float(per_query["cost"].max())},
        "endpoint_error_max": float(endpoint.max()),
        "max_violation_max": float(per_query["max_violation"].max()),
        "kkt_residual_max": float(per_query["kkt_residual"].max()),
        "iterations": {"mean": float(per_query["iterations"].mean()),
                       "max": int(per_query["iterations"].max())},
        "bounds_active_queries_fraction": float(per_query["bounds_active"].any(axis=1).mean()),
        "bounds_active_fraction": float(per_query["bounds_active"].mean()),
        "samples_on_bound_mean": float(per_query["samples_on_bound"].mean()),
    }


# ----------------------------------------------------------------------------- the sweep


class SweepResult(NamedTuple):
    """What :func:`run_sweep` wrote: the output folder, the table file and the summary
    (``table`` and ``summary`` are None on the processes other than 0 of a multi-process
    sweep)."""

    out_dir: Path
    table: Path
    summary: dict


def sweep_hash(cfg: SweepConfig) -> str:
    """The hash of every run (name and :func:`run_hash`): one output folder, one sweep."""
    text = json.dumps([[r.name, run_hash(r)] for r in cfg.runs])
    return hashlib.sha256(text.encode()).hexdigest()


def _open_out(out: Path, digest: str, resume: bool, cfg: SweepConfig) -> None:
    manifest = out / "manifest.json"
    if manifest.is_file():
        try:
            old = json.loads(manifest.read_text())["sweep_hash"]
        except (OSError, ValueError, KeyError, TypeError):
            raise SweepError(f"{manifest}: unreadable sweep manifest; delete {out} or choose another --out") from None
        if old != digest:
            raise SweepError(
                f"{out}: holds the results of a different configuration (sweep hash "
                f"{old[:12]}, this one {digest[:12]}); choose another output folder with "
                f"--out or delete {out}"
            )
        return
    if resume:
        raise SweepError(f"{out}: nothing to resume (no manifest.json); run without --resume")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SweepError(f"{out}: exists and is not a sweep folder; choose another output folder with --out")
    _write_json(manifest, {"sweep": cfg.name, "config": cfg.file, "sweep_hash": digest,
                           "runs": {r.name: run_hash(r) for r in cfg.runs}})


def _await_manifest(out: Path, digest: str, timeout_s: float = 600.0) -> None:
    """Processes other than 0: wait for process 0 to create (or accept) the folder."""
    manifest = out / "manifest.json"
    deadline = time.monotonic() + timeout_s
    while not manifest.is_file():
        if time.monotonic() > deadline:
            raise SweepError(f"{out}: process 0 did not create manifest.json within {timeout_s:.0f} s")
        time.sleep(0.2)
    old = json.loads(manifest.read_text())["sweep_hash"]
    if old != digest:
        raise SweepError(f"{out}: holds the results of a different configuration (sweep hash "
                         f"{old[:12]}, this one {digest[:12]})")


def _write_table(path_stem: Path, columns: dict[str, np.ndarray], fmt: str) -> Path:
    if fmt in ("auto", "parquet"):
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            if fmt == "parquet":
                raise SweepError("output.table: parquet needs pyarrow (pip install pyarrow), "
                                 "or set output.table: csv") from None
        else:
            table = pa.table({k: pa.array(v.tolist() if v.dtype == object else v) for k, v in columns.items()})
            path = path_stem.with_suffix(".parquet")
            write_atomic(path, lambda f: pq.write_table(table, f))
            return path
    import csv
    import io

    path = path_stem.with_suffix(".csv")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(list(columns))
    cols = [c.tolist() for c in columns.values()]
    writer.writerows(zip(*cols))
    write_atomic(path, lambda f: f.write(buf.getvalue().encode()))
    return path


def _versions() -> dict[str, str]:
    import jax
    import jaxlib

    import mtm_jax

    return {"mtm_jax": mtm_jax.__version__, "jax": jax.__version__,
            "jaxlib": jaxlib.__version__, "numpy": np.__version__,
            "python": sys.version.split()[0], "platform": platform.platform()}


def _device_info(devices) -> dict:
    import jax

    d = devices[0]
    return {"platform": d.platform, "kind": d.device_kind, "count": len(devices),
            "process_count": jax.process_count()}


def run_sweep(config, out_dir=None, *, resume: bool = False, progress: bool | None = None,
              log: Callable[[str], None] | None = None, devices=None) -> SweepResult:
    """Run every run of a sweep configuration and write its outputs (see module docstring).

    Args:
        config: a :class:`~mtm_jax.config.SweepConfig` or the path of a YAML file.
        out_dir: the output folder (default: the config's ``output.dir``, relative to the
            working directory).
        resume: require an existing sweep folder of this configuration to continue (a rerun
            without ``resume`` continues too; ``resume`` only refuses to start afresh).
        progress: show a tqdm progress bar (default: when stderr is a terminal).
        log: where to send one-line notes (default: stderr).
        devices: JAX devices to shard each chunk over (default: all local devices).

    Returns:
        :class:`SweepResult`.

    Raises:
        ConfigError: an invalid config, or one whose queries violate its own bounds.
        SweepError: the output folder holds another sweep or is not a sweep folder.
    """
    from tqdm.auto import tqdm

    started = time.perf_counter()
    cfg = config if isinstance(config, SweepConfig) else load_config(config)
    out = Path(cfg.output.dir if out_dir is None else out_dir)
    log = log or (lambda msg: print(msg, file=sys.stderr))
    query_sets = []
    for run in cfg.runs:  # every config error before any output
        qs = build_queries(run, cfg.file)
        check_feasible(run, qs, cfg.file)
        query_sets.append(qs)
    total = sum(qs.n_queries for qs in query_sets)
    digest = sweep_hash(cfg)
    import jax

    rank, world = jax.process_index(), jax.process_count()
    if rank == 0:
        _open_out(out, digest, resume, cfg)
    else:
        _await_manifest(out, digest)
    solver_cache: dict = {}
    runs_summary, columns, figures = [], [], []
    disable = (not sys.stderr.isatty()) if progress is None else not progress
    with tqdm(total=total, unit="query", desc=cfg.name, disable=disable, file=sys.stderr) as bar:
        for run, qs in zip(cfg.runs, query_sets):
            key = run.solver
            if key not in solver_cache:
                solver_cache[key] = ChunkSolver(run.solver.build(), devices)
            chunk_solver = solver_cache[key]
            t0 = time.perf_counter()
            plan, reused = _solve_chunks(run, cfg, out, qs, chunk_solver, bar, log, rank, world)
            if world > 1:
                if rank != 0:
                    continue
                _wait_for_chunks(run, out, plan, qs.n_queries, bar, log)
            solve_s = time.perf_counter() - t0
            per_query, figs = _assemble_run(run, cfg, out, qs, plan, cfg.output.trajectories,
                                            cfg.figures)
            figures += figs
            columns.append(_table_columns(run, qs, per_query))
            agg = _aggregate(per_query, qs.n_queries, qs.starts.shape[-1])
            runs_summary.append({
                "name": run.name, "params": dict(run.params), "hash": run_hash(run),
                "shapes": list(qs.shapes), "T": int(qs.demos.shape[2]),
                "chunks": plan.n_chunks, "chunk_size": plan.size, "padded_chunk": plan.padded,
                "chunks_reused": reused, "solve_wall_s": solve_s, **agg,
            })
            if not agg["all_converged"]:
                log(f"warning: {run.name}: {agg['not_converged']} query-dimensions did not "
                    "converge (column 'converged' of the table)")
    if rank != 0:  # process 0 writes the outputs
        return SweepResult(out, None, None)
    keys = list(dict.fromkeys(k for c in columns for k in c))
    table = {k: np.concatenate([c[k] if k in c else np.full(len(c["run"]), None, object)
                                for c in columns]) for k in keys}
    table_path = _write_table(out / "results", table, cfg.output.table)
    summary = {
        "sweep": cfg.name, "config_file": cfg.file, "config": cfg.raw, "sweep_hash": digest,
        "versions": _versions(), "device": _device_info(next(iter(solver_cache.values())).devices),
        "wall_time_s": time.perf_counter() - started, "table": str(table_path),
        "figures": figures, "runs": runs_summary,
        "all_converged": all(r["all_converged"] for r in runs_summary),
    }
    _write_json(out / "summary.json", summary)
    return SweepResult(out, table_path, summary)


def _solve_chunks(run, cfg, out, qs, chunk_solver, bar, log, rank=0, world=1) -> tuple[_Plan, int]:
    """Solve the run's unfinished chunks ``k`` with ``k % world == rank``; returns the plan
    and the number of finished chunks found."""
    group, starts, goals = qs.flat()
    n = qs.n_queries
    t, dim = qs.demos.shape[2:]
    demos = qs.demos.reshape(-1, t, dim)
    flat = (demos, chord_deviation(demos), group, starts, goals)
    plan = _plan(run, n, chunk_solver.n_devices)
    h = run_hash(run)
    chunk_dir = _chunk_path(out, run.name, 0).parent
    if world == 1 and chunk_dir.is_dir():  # temporary files of an interrupted writer
        for stale in chunk_dir.glob(".chunk_*.npz.tmp*"):
            stale.unlink()
    reused = 0
    pending = None
    for k in range(plan.n_chunks):
        a, b = plan.bounds(k, n)
        path = _chunk_path(out, run.name, k)
        if k % world != rank:  # another process's chunk
            continue
        if _chunk_is_done(path, h, k, a, b):
            reused += 1
            bar.update(b - a)
            continue
        idx = np.minimum(np.arange(a, a + plan.padded), b - 1)  # pad with the last query
        # Dispatch chunk k (asynchronous) before waiting for chunk k - 1.
        started = (k, a, b, path, _dispatch(run, flat, idx, chunk_solver, cfg.file))
        if pending is not None:
            _finish_chunk(pending, h, bar)
        pending = started
    if pending is not None:
        _finish_chunk(pending, h, bar)
    if reused:
        log(f"{run.name}: reused {reused} of {plan.n_chunks} finished chunks")
    return plan, reused


def jax_process_count() -> int:
    import jax

    return jax.process_count()


def _wait_for_chunks(run, out, plan, n_queries, bar, log, poll_s: float = 1.0) -> None:
    """Process 0 of a multi-process sweep: wait until every chunk of ``run`` is written."""
    h = run_hash(run)
    missing = [k for k in range(plan.n_chunks) if k % jax_process_count() != 0]
    told = False
    while missing:
        still = []
        for k in missing:
            a, b = plan.bounds(k, n_queries)
            if _chunk_is_done(_chunk_path(out, run.name, k), h, k, a, b):
                bar.update(b - a)
            else:
                still.append(k)
        missing = still
        if missing:
            if not told:
                log(f"{run.name}: waiting for {len(missing)} chunks of the other processes")
                told = True
            time.sleep(poll_s)
