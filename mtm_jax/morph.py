"""Public entry points: ``morph`` (one query) and ``morph_batch`` (many), Algorithm 1.

Every task dimension of every query is an independent problem (paper, section 2.2):

    minimize  J(x) = sum_{t=1}^{T-2} ((d_{t-1} - 2 d_t + d_{t+1}) - (x_{t-1} - 2 x_t + x_{t+1}))^2
    s.t.      x_0 = start, x_{T-1} = goal, lower_t <= x_t <= upper_t.

Without active bounds the optimum is the demo plus a linear ramp between the endpoint
offsets (J = 0): the tridiagonal second-difference matrix of the interior is invertible.
With active bounds, a solver backend (``mtm_jax.solvers``) finds the optimum of the
box-constrained QP in offset form; all ``B x D`` problems run in parallel in one jitted call.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from mtm_jax import _validate as v
from mtm_jax.cost import second_difference
from mtm_jax.solvers import BoxQP, kkt_residual, resolve_solver


class MorphResult(NamedTuple):
    """Result of :func:`morph_batch` (shapes below) or :func:`morph` (without the ``B`` axis).

    Attributes:
        x: ``(B, T, D)`` float64 trajectories; ``x[:, 0] == starts`` and
            ``x[:, -1] == goals`` exactly.
        cost: ``(B, D)`` the pattern cost J of eq. (2) of ``x`` (units of x^2 / sample^4);
            exactly 0 where the closed form is the optimum (it has J = 0 in exact
            arithmetic; ``x`` equals demo + ramp to within rounding).
        converged: ``(B, D)`` bool; False means ``x`` is not certified optimal: do not use
            it as if it were.
        kkt_residual: ``(B, D)`` scaled projected-gradient norm of ``x`` (see
            :func:`mtm_jax.solvers.kkt_residual`), 0 at the optimum.
        iterations: ``(B, D)`` int32 solver iterations (0 where the closed form is optimal).
        max_violation: ``(B, D)`` largest ``max(lower - x, x - upper, 0)`` over samples, in
            units of x (0 up to rounding for the exact solver).
    """

    x: Array
    cost: Array
    converged: Array
    kkt_residual: Array
    iterations: Array
    max_violation: Array


def _to_time_major(a: Array) -> Array:
    b, t, d = a.shape
    return jnp.transpose(a, (1, 0, 2)).reshape(t, b * d)


def _from_time_major(a: Array, b: int, d: int) -> Array:
    return jnp.transpose(a.reshape(a.shape[0], b, d), (1, 0, 2))


def _closed_form(demos: Array, starts: Array, goals: Array) -> Array:
    """The unconstrained optimum: demo plus the linear ramp of endpoint offsets, ``(B, T, D)``."""
    t = demos.shape[-2]
    frac = (jnp.arange(t, dtype=demos.dtype) / (t - 1))[:, None]
    off0 = starts - demos[..., 0, :]
    off1 = goals - demos[..., -1, :]
    base = demos + off0[:, None, :] + frac * (off1 - off0)[:, None, :]
    # The endpoints exactly (base rounds to within an ulp of them); a select fuses into
    # the same pass, where .at[].set would copy the array twice more.
    idx = jnp.arange(t)[:, None]
    return jnp.where(idx == 0, starts[:, None, :], jnp.where(idx == t - 1, goals[:, None, :], base))


def _finish(demos, x, converged, kkt, iterations, lower, upper, closed_form):
    cost_diff = second_difference(demos) - second_difference(x)
    cost = jnp.where(closed_form, 0.0, jnp.sum(cost_diff * cost_diff, axis=-2))
    viol = jnp.zeros(x.shape[::2], x.dtype)
    if lower is not None:
        viol = jnp.maximum(viol, jnp.max(lower - x, axis=-2))
    if upper is not None:
        viol = jnp.maximum(viol, jnp.max(x - upper, axis=-2))
    return MorphResult(x, cost, converged, kkt, iterations, viol)


@jax.jit
def _morph_unbounded(demos, starts, goals):
    b, _, d = starts.shape[0], demos.shape[-2], demos.shape[-1]
    demos = jnp.broadcast_to(demos, (b,) + demos.shape[-2:])
    x = _closed_form(demos, starts, goals)
    zeros = jnp.zeros((b, d), demos.dtype)
    # J of the closed form is exactly 0 (the ramp has no second differences); evaluating it
    # on x would only measure rounding, at several times the cost of the solve itself.
    return MorphResult(x, zeros, jnp.ones((b, d), bool), zeros, jnp.zeros((b, d), jnp.int32),
                       zeros)


def _offset_problem(demos, starts, goals, lower, upper):
    """Offset-form problem (time-major) and the base trajectory it is relative to."""
    b, t, d = lower.shape
    base = _closed_form(demos, starts, goals)
    lo = (lower - base).at[:, 0, :].set(0.0).at[:, -1, :].set(0.0)
    hi = (upper - base).at[:, 0, :].set(0.0).at[:, -1, :].set(0.0)
    frac = (jnp.arange(t, dtype=demos.dtype) / (t - 1))[:, None]
    line = starts[:, None, :] + frac * (goals - starts)[:, None, :]
    rng = jnp.max(demos, axis=-2) - jnp.min(demos, axis=-2)
    scale = jnp.maximum(rng, jnp.abs(goals - starts))
    scale = jnp.where(scale > 0, scale, 1.0).reshape(b * d)
    problem = BoxQP(
        _to_time_major(lo), _to_time_major(hi), _to_time_major(line - base), scale
    )
    return problem, base


def _assemble(base, delta, problem, lower, upper, out_converged, out_iterations):
    b, t, d = base.shape
    kkt = kkt_residual(delta, problem.lower, problem.upper, problem.scale)
    delta_btd = _from_time_major(delta, b, d)
    # Samples that the solver put exactly on a bound are that bound, bit for bit.
    x = jnp.where(
        delta_btd == _from_time_major(problem.lower, b, d),
        lower,
        jnp.where(delta_btd == _from_time_major(problem.upper, b, d), upper, base + delta_btd),
    )
    x = x.at[:, 0, :].set(base[:, 0, :]).at[:, -1, :].set(base[:, -1, :])
    return x, kkt.reshape(b, d), out_converged.reshape(b, d), out_iterations.reshape(b, d)


@jax.jit
def _prepare(demos, starts, goals, lower, upper):
    b, d = starts.shape
    t = demos.shape[-2]
    demos = jnp.broadcast_to(demos, (b, t, d))
    lower = jnp.broadcast_to(lower, (b, t, d))
    upper = jnp.broadcast_to(upper, (b, t, d))
    problem, base = _offset_problem(demos, starts, goals, lower, upper)
    # The closed form (delta = 0) is the optimum (J = 0) wherever it is feasible.
    trivial = jnp.all((problem.lower <= 0.0) & (problem.upper >= 0.0), axis=0)
    return problem, base, trivial


@partial(jax.jit, static_argnames=("solver",))
def _solve_columns(problem: BoxQP, columns, solver, delta, converged, iterations):
    """Solve the problems in ``columns`` and write their results into the full arrays."""
    out = solver.solve(BoxQP(*(a[..., columns] for a in problem)))
    return (
        delta.at[:, columns].set(out.delta),
        converged.at[columns].set(out.converged),
        # set, not add: padded columns repeat a problem, and must count it once
        iterations.at[columns].set(iterations[columns] + out.iterations),
    )


@jax.jit
def _finish_bounded(demos, starts, base, problem, lower, upper, delta, converged, iterations,
                    trivial):
    b, d = starts.shape
    t = demos.shape[-2]
    demos = jnp.broadcast_to(demos, (b, t, d))
    lower = jnp.broadcast_to(lower, (b, t, d))
    upper = jnp.broadcast_to(upper, (b, t, d))
    x, kkt, conv, its = _assemble(base, delta, problem, lower, upper, converged, iterations)
    return _finish(demos, x, conv, kkt, its, lower, upper, trivial.reshape(b, d))


def _bucket(n_active: int, n: int) -> int:
    """Padded size of the solved subset: one of n/8, n/4, n/2, n, so that a sweep with a
    fixed chunk shape compiles the solver at most four times."""
    for frac in (8, 4, 2):
        if n_active <= n // frac:
            return max(n // frac, 1)
    return n


def _solve_bounded(demos, starts, goals, lower, upper, solver) -> MorphResult:
    problem, base, trivial = _prepare(demos, starts, goals, lower, upper)
    n = trivial.shape[0]
    delta = jnp.zeros_like(problem.lower)
    converged, iterations = jnp.ones(n, bool), jnp.zeros(n, jnp.int32)
    # Only problems whose bounds are active need a solver: gather them (padded to a bucket
    # size by repeating one of them) instead of running every lane. A solver with several
    # passes gets the problems each pass left uncertified.
    todo = np.flatnonzero(~np.asarray(trivial))
    for current in solver.passes() if hasattr(solver, "passes") else (solver,):
        if todo.size == 0:
            break
        size = _bucket(todo.size, n)
        if current.jittable:
            columns = np.full(size, todo[0])
            columns[: todo.size] = todo
            delta, converged, iterations = _solve_columns(
                problem, jnp.asarray(columns), current, delta, converged, iterations
            )
        else:
            out = current.solve(BoxQP(*(np.asarray(a)[..., todo] for a in problem)))
            delta = jnp.asarray(delta).at[:, todo].set(out.delta)
            converged = jnp.asarray(converged).at[todo].set(out.converged)
            iterations = jnp.asarray(iterations).at[todo].add(out.iterations)
        todo = todo[~np.asarray(converged)[todo]]
    return _finish_bounded(demos, starts, base, problem, lower, upper, delta, converged,
                           iterations, trivial)


def _check_inputs(demos, starts, goals, lower, upper):
    demos = v.as_float64("demos", demos)
    starts = v.as_float64("starts", starts)
    goals = v.as_float64("goals", goals)
    if demos.ndim not in (2, 3):
        raise ValueError(
            f"demos: expected (B, T, D) or one shared demo (T, D), got shape {demos.shape}"
        )
    t, d = demos.shape[-2:]
    if t < 3:
        raise ValueError(f"demos: need T >= 3 samples (second differences), got T = {t}")
    if d < 1:
        raise ValueError(f"demos: need at least one dimension, got shape {demos.shape}")
    for name, arr in (("starts", starts), ("goals", goals)):
        if arr.ndim != 2 or arr.shape[1] != d:
            raise ValueError(f"{name}: expected (B, D) with D = {d}, got shape {arr.shape}")
    b = starts.shape[0]
    if b < 1:
        raise ValueError("starts: need at least one query (B >= 1), got B = 0")
    if goals.shape[0] != b:
        raise ValueError(f"goals: expected B = {b} rows like starts, got shape {goals.shape}")
    if demos.ndim == 3 and demos.shape[0] != b:
        raise ValueError(
            f"demos: {demos.shape[0]} demos for B = {b} queries; give (B, T, D) or one (T, D)"
        )
    v.require_finite("demos", demos)
    v.require_finite("starts", starts)
    v.require_finite("goals", goals)
    shape = (b, t, d)
    lo = None if lower is None else v.broadcast_bound("lower", lower, shape)
    hi = None if upper is None else v.broadcast_bound("upper", upper, shape)
    if lo is not None and (lo == np.inf).any():
        raise ValueError(f"lower: +inf at {v.index_str(v.first_index(lo == np.inf))}: infeasible")
    if hi is not None and (hi == -np.inf).any():
        raise ValueError(f"upper: -inf at {v.index_str(v.first_index(hi == -np.inf))}: infeasible")
    if lo is not None and hi is not None:
        bad = lo > hi
        if bad.any():
            idx = v.first_index(bad)
            raise ValueError(
                f"lower > upper at {v.index_str(idx)}: {lo[idx]} > {hi[idx]} (infeasible)"
            )
    for name, pts, k in (("starts", starts, 0), ("goals", goals, t - 1)):
        for bname, bnd, op in (("lower", lo, np.less), ("upper", hi, np.greater)):
            if bnd is None:
                continue
            bad = op(pts, bnd[:, k, :])
            if bad.any():
                q, j = v.first_index(bad)
                raise ValueError(
                    f"{name}[{q}, {j}] = {pts[q, j]} is outside its own bound "
                    f"{bname}[{q}, {k}, {j}] = {bnd[q, k, j]} (infeasible)"
                )
    # Pass the bounds in their original (smaller) shapes: they broadcast inside jit.
    if lo is not None or hi is not None:
        lo_src = -np.inf if lower is None else v.as_float64("lower", lower)
        hi_src = np.inf if upper is None else v.as_float64("upper", upper)
        lo_src = np.asarray(lo_src, np.float64)
        hi_src = np.asarray(hi_src, np.float64)
    else:
        lo_src = hi_src = None
    return demos, starts, goals, lo_src, hi_src


def morph_batch(demos, starts, goals, lower=None, upper=None, *, solver="exact",
                obstacles=None, device_arrays=False) -> MorphResult:
    """Morph demos to new starts and goals (Algorithm 1), all queries and dimensions at once.

    Args:
        demos: ``(B, T, D)`` demos, or one ``(T, D)`` demo shared by all ``B`` queries.
        starts: ``(B, D)`` new starts ``x'_0``.
        goals: ``(B, D)`` new goals ``x'_{T-1}``.
        lower, upper: per-sample bounds ``l_t <= x_t <= u_t``: ``None`` (unbounded) or
            anything that broadcasts to ``(B, T, D)`` (a scalar, ``(D,)``, ``(T, D)``,
            ``(B, T, D)``); ``-inf`` / ``+inf`` mean no bound. ``lower == upper`` fixes a
            sample.
        solver: ``"exact"`` (default, :class:`mtm_jax.solvers.Exact`), ``"lbfgsb"`` (the
            paper's L-BFGS-B through jaxopt), ``"scipy"`` (scipy's L-BFGS-B, one problem at
            a time, a reference), or a solver instance with its options.
        obstacles: ``None`` or :class:`mtm_jax.Spheres`: the trajectories then also avoid
            these obstacles (Algorithm 2, :func:`mtm_jax.avoid.morph_avoiding`; the result
            is an :class:`mtm_jax.AvoidResult`, whose first fields are these).
        device_arrays: return JAX arrays on the device instead of numpy arrays (for
            multi-device pipelines that keep results on their devices). They are float64:
            compute with them under ``jax.enable_x64(True)``, or JAX silently drops them to
            float32.

    Inputs of any real dtype are converted to float64, and the computation runs in float64
    (x64 is enabled for the call only).

    Returns:
        :class:`MorphResult` of numpy arrays (float64, bool, int32) with ``B`` leading.

    Raises:
        ValueError / TypeError naming the argument: wrong shapes, ``T < 3``, non-finite
        demos, starts or goals, NaN bounds, ``lower > upper``, a start or goal outside its
        own bounds.
    """
    solver = resolve_solver(solver)
    with jax.enable_x64(True):
        demos, starts, goals, lo, hi = _check_inputs(demos, starts, goals, lower, upper)
        if obstacles is not None:
            from mtm_jax.avoid import morph_avoiding

            res = morph_avoiding(demos, starts, goals, lower, upper, obstacles=obstacles,
                                 solver=solver)
        elif lo is None:
            res = _morph_unbounded(demos, starts, goals)
        else:
            res = _solve_bounded(demos, starts, goals, lo, hi, solver)
        if device_arrays:
            return res
        # numpy out: a float64 JAX array silently computes in float32 in any later jnp
        # operation (even res.x.mean()) once x64 is off again outside this call.
        return type(res)(*(np.asarray(f) for f in res))


def morph(demo, start, goal, lower=None, upper=None, *, solver="exact",
          obstacles=None) -> MorphResult:
    """One query of :func:`morph_batch`.

    Args:
        demo: ``(T, D)``.
        start, goal: ``(D,)``.
        lower, upper: ``None`` or broadcastable to ``(T, D)``.
        solver: as in :func:`morph_batch`.
        obstacles: ``None`` or :class:`mtm_jax.Spheres` with ``(K, D)`` centers, as in
            :func:`morph_batch`.

    Returns:
        :class:`MorphResult` with ``x`` ``(T, D)`` and ``(D,)`` fields (an
        :class:`mtm_jax.AvoidResult` without the ``B`` axis with obstacles).
    """
    demo = v.as_float64("demo", demo)
    start = v.as_float64("start", start)
    goal = v.as_float64("goal", goal)
    if demo.ndim != 2:
        raise ValueError(f"demo: expected (T, D), got shape {demo.shape}")
    for name, arr in (("start", start), ("goal", goal)):
        if arr.shape != (demo.shape[1],):
            raise ValueError(f"{name}: expected ({demo.shape[1]},), got shape {arr.shape}")
    add_b = lambda name, a: None if a is None else v.as_float64(name, a)[None]
    res = morph_batch(demo, start[None], goal[None], add_b("lower", lower),
                      add_b("upper", upper), solver=solver, obstacles=obstacles)
    return type(res)(*(f[0] for f in res))
