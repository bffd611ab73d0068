"""The host side of obstacle avoidance (Algorithm 2): the rounds over all queries, each round a
batched plan (:mod:`mtm_jax.avoidance._kernel`) and a batched exact solve."""

from __future__ import annotations

import numpy as np

from mtm_jax import _boundary as v
from mtm_jax.avoidance._kernel import final_metrics, plan_round
from mtm_jax.avoidance.options import AvoidOptions
from mtm_jax.morphing import morph_batch
from mtm_jax.obstacles import colliding, enclosing_spheres
from mtm_jax.results import AvoidResult, MorphResult, Status


def chunks(indices: np.ndarray, size: int):
    """Fixed-size chunks of ``indices``; the last one padded with its last index."""
    for s in range(0, len(indices), size):
        part = indices[s:s + size]
        yield part, np.concatenate([part, np.full(size - len(part), part[-1])])


def _plan_flipping(x, centers, radii, corners, lo, hi, opts: AvoidOptions, n: int):
    """:func:`_plan` for a chunk (first ``n`` rows are real); where an obstacle's corners
    conflict with the user's bounds, go around that obstacle the other way and plan again
    (at most once per obstacle and query)."""
    k = radii.shape[1]
    flip = np.zeros(radii.shape, bool)
    out = [np.array(a)[:n] for a in plan_round(x, centers, radii, corners, lo, hi, flip, opts.window,
                                          opts.max_inflation)]
    for _ in range(k):
        conflict, pair = out[3], out[4]
        rows = np.flatnonzero(conflict & (pair[:, 0] >= 0) & (pair[:, 1] < 0))
        rows = rows[~flip[rows, pair[rows, 0]]]
        if len(rows) == 0:
            break
        flip[rows, pair[rows, 0]] = True
        trial = [np.asarray(a)[:n] for a in plan_round(x, centers, radii, corners, lo, hi, flip,
                                                  opts.window, opts.max_inflation)]
        for acc, val in zip(out, trial):
            acc[rows] = val[rows]
    return out


def run_rounds(x, demos, centers, radii, lo, hi, opts: AvoidOptions, status, kkt, iters):
    """The rounds of Algorithm 2 over all queries (a host loop over rounds and fixed-size
    chunks of the queries that still collide; each chunk is one batched plan and solve).

    Where two obstacles' corners conflict on a sample (their crossings touch: the gap
    between them is narrower than the samples are apart), the query restarts from its
    initial trajectory with the pair replaced by its smallest enclosing sphere: being free
    of it implies being free of both. Returns ``x, solver_ok, rounds, merges, safe_radii``.
    """
    b, t, d = x.shape
    k = centers.shape[1]
    x_init = x.copy()
    c_work = np.array(centers)
    r_work = np.where(radii > 0, radii + opts.margin, 0.0)
    pinned = (lo == hi).all(-1)
    pinned[:, 0] = pinned[:, -1] = True
    size = min(opts.chunk_size, b)
    corners = np.full((b, k, t, d), np.nan)
    solver_ok = np.ones((b, d), bool)
    rounds = np.zeros(b, np.int32)
    merges = np.zeros(b, np.int32)
    safe_radii = np.zeros((b, k))
    todo = np.flatnonzero(status == Status.SUCCESS)
    for rnd in range(opts.max_iterations + 1):
        hit = np.zeros(len(todo), bool)
        for j, (part, idx) in enumerate(chunks(todo, size)):
            flags = np.asarray(colliding(x[idx], c_work[idx], r_work[idx]))
            hit[j * size: j * size + len(part)] = flags[: len(part)]
        todo = todo[hit]
        if len(todo) == 0:
            break
        if rnd == opts.max_iterations:
            status[todo] = Status.STILL_COLLIDING
            break
        keep = np.ones(len(todo), bool)
        for j, (part, idx) in enumerate(chunks(todo, size)):
            n = len(part)
            lower, upper, new_corners, conflict, pair, safe = _plan_flipping(
                x[idx], c_work[idx], r_work[idx], corners[idx], lo[idx], hi[idx], opts, n)
            res = morph_batch(demos[idx], x[idx, 0], x[idx, -1],
                              _pad(lower, size), _pad(upper, size), solver=opts.solver)
            conv = np.asarray(res.success)[:n]
            ok = ~conflict & conv.all(axis=1)
            upd = part[~conflict]
            x[upd] = np.asarray(res.x)[:n][~conflict]
            corners[upd] = new_corners[~conflict]
            kkt[upd] = np.asarray(res.kkt_residual)[:n][~conflict]
            iters[upd] += np.asarray(res.iterations)[:n][~conflict]
            rounds[upd] += 1
            safe_radii[upd] = np.maximum(safe_radii[upd], safe[~conflict])
            solver_ok[upd] &= conv[~conflict]
            status[part[~conflict & ~ok]] = Status.SOLVE_FAILED
            keep[j * size: j * size + n] = ok
            # Conflicts between two obstacles: merge them and restart the query.
            merge = conflict & (pair[:, 1] >= 0)
            status[part[conflict & ~merge]] = Status.NO_ROOM
            q, a, bb = part[merge], pair[merge, 0], pair[merge, 1]
            if len(q):
                cm, rm = enclosing_spheres(c_work[q, a], r_work[q, a], c_work[q, bb], r_work[q, bb])
                dist = np.linalg.norm(x_init[q] - cm[:, None], axis=-1)  # (M, T)
                blocked = ((dist < rm[:, None]) & pinned[q]).any(axis=1)
                c_work[q, a], r_work[q, a], r_work[q, bb] = cm, rm, 0.0
                x[q] = x_init[q]
                corners[q] = np.nan
                safe_radii[q] = 0.0
                merges[q] += 1
                rounds[q] += 1
                status[q[blocked]] = Status.NO_ROOM
                keep[j * size + np.flatnonzero(merge)] = ~blocked
        todo = todo[keep]
    safe_radii[merges > 0] = np.nan
    return [x, solver_ok, rounds, merges, safe_radii]


def _pad(a: np.ndarray, size: int) -> np.ndarray:
    """Rows of ``a`` padded to ``size`` with copies of its last row."""
    if len(a) == size:
        return a
    return np.concatenate([a, np.repeat(a[-1:], size - len(a), axis=0)])


def finish(x, demos, centers, radii, lo, hi, opts, status, kkt, iters, solver_ok, rounds,
           merges, safe_radii) -> AvoidResult:
    """The :class:`AvoidResult` of the final trajectories (metrics checked exactly on them)."""
    b, t, d = x.shape
    r_eff = np.where(radii > 0, radii + opts.margin, 0.0)
    out = [[] for _ in range(4)]
    size = min(opts.chunk_size, b)
    for part, idx in chunks(np.arange(b), size):
        vals = final_metrics(x[idx], demos[idx], centers[idx], radii[idx], r_eff[idx],
                             lo[idx], hi[idx])
        for acc, val in zip(out, vals):
            acc.append(np.asarray(val)[: len(part)])
    cost, viol, clear, free = (np.concatenate(a) for a in out)
    status = np.where((status == Status.SUCCESS) & ~free, Status.STILL_COLLIDING,
                      status).astype(np.int32)
    morph = MorphResult(x, cost, np.where(solver_ok, Status.SUCCESS, Status.MAX_STEPS).astype(
        np.int32), kkt, iters.astype(np.int32), viol)
    return AvoidResult(morph, status, free, clear, rounds, merges, safe_radii)
