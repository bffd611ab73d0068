"""Face solves and the KKT certificate of the MTM box QP, parallel in time.

A *face* pins some samples at their bounds (always the two endpoints and any sample with
``lower == upper``). Its optimum minimizes ``||D2 delta||^2`` over the free samples.
Setting the gradient ``D2^T D2 delta`` to zero at a free sample ``t`` says that the second
differences ``w = D2 delta`` (with the natural convention ``w_0 = w_{T-1} = 0``) are linear
across ``t``: on every run of free samples ``w`` is linear and ``delta`` a cubic, so the face
optimum is a discrete cubic spline with knots at the pinned samples.

Only the pinned samples next to a free one (*knots*) carry unknowns: inside a run of pinned
samples ``w`` is the second difference of the bound values. Between consecutive knots ``a``
and ``b`` with ``n = b - a`` free steps, ``w`` linear from ``w_a`` to ``w_b`` and
``delta_a``, ``delta_b`` given, summing twice gives ``delta`` in closed form; continuity of
the slope at each knot gives one equation per knot (derived in the module's tests):

    (n - 1/n) w_prev + (2 (n + m) + 1/n + 1/m) w_knot + (m - 1/m) w_next
        = 6 ((delta_next - delta_knot) / m - (delta_knot - delta_prev) / n),

``n``, ``m`` the gaps to the neighbouring knots (1 with the neighbour's own value where that
neighbour is pinned). The system is tridiagonal and strictly diagonally dominant (condition
number below 3), so the face optimum is accurate to a few rounding units of its own size at
any T: unlike the normal equations (condition ~T^4) or QR of ``D2`` (~T^2).

Work per face: a handful of passes over the ``(T, N)`` samples (knot ranks, gathers, the
closed-form evaluation, multipliers) and an ``O(K)`` tridiagonal solve over at most
``max_knots`` knots per column (two per interval of contact, one per isolated contact); the
only sequential pass over time is a running count. Columns with more knots are not solved
(and never certified).

The certificate (:func:`certify`): the returned trajectory is within rounding of the optimum
of the face it identifies, every free sample of that optimum lies within its bounds, and
every pinned sample's multiplier has the right sign. The problem is strictly convex, so this
is the global optimum. Tolerances are relative to the solution's own size (scale-free: the
same problem scaled by 1e-9 or 1e9 gets the same verdict).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array, lax

from mtm_jax._problem import D2_COLUMNS, BoxQP

#: Rounding allowance of the certificate, in units of the float's epsilon times the size of
#: the quantity checked (solution size for violations, second-difference size for multipliers).
ROUNDING = 64.0
#: ``success`` for a backend that is not exact means: within this distance (relative to the
#: solution's size) of the certified optimum of the face the backend's answer identifies.
DISTANCE_TOL = 1e-9


class FaceSolution(NamedTuple):
    """The optimum of a face, for ``(T, N)`` columns.

    Attributes:
        delta: ``(T, N)`` the face optimum (pinned samples exactly their bound values).
        knot: ``(T, N)`` bool, the knots: pinned samples next to a free one, and the ends.
        gap: ``(T, N)`` int32, the index of the last knot at or before each sample (free
            samples with the same index lie between the same two knots).
        knots: ``(K, N)`` int32 the knots' sample indices (``T - 1`` in unused slots).
        knot_multiplier: ``(K, N)`` the gradient ``D2^T D2 delta`` at each knot (the KKT
            multiplier of its bound: >= 0 at a lower bound, <= 0 at an upper one); pins
            inside longer runs get theirs from :func:`multipliers`.
        violation_tol: ``(N,)`` a free sample violates a bound when it is beyond it by more.
        multiplier_tol: ``(N,)`` a multiplier has the wrong sign when it is beyond 0 by more.
        exact: ``(N,)`` bool: the face has at most ``max_knots`` knots and was solved (False:
            ``delta`` is meaningless).
    """

    delta: Array
    knot: Array
    gap: Array
    knots: Array
    knot_multiplier: Array
    violation_tol: Array
    multiplier_tol: Array
    exact: Array


def _prev(a: Array, fill) -> Array:
    """``a[t - 1]`` at ``t`` (``fill`` at 0), time-major."""
    return jnp.concatenate([jnp.full_like(a[:1], fill), a[:-1]], axis=0)


def _next(a: Array, fill) -> Array:
    """``a[t + 1]`` at ``t`` (``fill`` at ``T - 1``), time-major."""
    return jnp.concatenate([a[1:], jnp.full_like(a[:1], fill)], axis=0)


def running_count(mask: Array) -> Array:
    """Inclusive count of True along time, ``(T, N)`` int32 (a scan: with the whole batch in
    its carry it is the cheapest prefix sum XLA offers on a CPU)."""

    def step(total, m):
        total = total + m
        return total, total

    return lax.scan(step, jnp.zeros(mask.shape[1:], jnp.int32), mask.astype(jnp.int32))[1]


def _tridiagonal(a: Array, b: Array, c: Array, r: Array, count: Array | None) -> Array:
    """Thomas algorithm over axis 0 of ``(K, N)`` systems ``a x_{k-1} + b x_k + c x_{k+1} = r``
    (strictly diagonally dominant here, so no pivoting is needed). With ``count`` (a traced
    scalar) only the first ``count`` rows are solved, the rows below being inert (solution
    0): a loop of dynamic length, which reverse-mode differentiation cannot transpose, so
    ``count=None`` (a scan over all rows) is the differentiable form."""
    zero = jnp.zeros_like(r[0])
    if count is None:
        def fwd(carry, row):
            cp, rp = carry
            ak, bk, ck, rk = row
            inv = 1.0 / (bk - ak * cp)
            out = (ck * inv, (rk - ak * rp) * inv)
            return out, out

        _, (cp, rp) = lax.scan(fwd, (zero, zero), (a, b, c, r))

        def bwd(x_next, row):
            x = row[1] - row[0] * x_next
            return x, x

        return lax.scan(bwd, zero, (cp, rp), reverse=True)[1]

    def forward(k, carry):
        cp, rp, c_all, r_all = carry
        ak, bk, ck, rk = a[k], b[k], c[k], r[k]
        inv = 1.0 / (bk - ak * cp)
        cp, rp = ck * inv, (rk - ak * rp) * inv
        return cp, rp, c_all.at[k].set(cp), r_all.at[k].set(rp)

    _, _, cp, rp = lax.fori_loop(0, count, forward, (zero, zero, jnp.zeros_like(c),
                                                     jnp.zeros_like(r)))

    def backward(i, carry):
        x_next, x_all = carry
        k = count - 1 - i
        x = rp[k] - cp[k] * x_next
        return x, x_all.at[k].set(x)

    return lax.fori_loop(0, count, backward, (zero, jnp.zeros_like(r)))[1]


def gather_columns(table: Array, index: Array) -> Array:
    """``table[index[t, n], n]`` for a small ``(K, N)`` table and ``(T, N)`` indices (a flat
    gather: XLA's two-dimensional gather indices cost more than the lookups)."""
    k, n = table.shape
    flat = index * n + lax.broadcasted_iota(jnp.int32, index.shape, 1)
    return jnp.take(table.reshape(k * n), flat, mode="clip")


def _spline_face(pinned: Array, v: Array, max_knots: int, trim: bool = True):
    """The spline solve of a face: ``(delta, knot, gap, knots, knot_multiplier, w_size, ok)``."""
    t_len, n_cols = pinned.shape
    dt = v.dtype
    k_max = max_knots
    free = ~pinned
    t_idx = lax.broadcasted_iota(jnp.int32, pinned.shape, 0)
    end = (t_idx == 0) | (t_idx == t_len - 1)
    knot = (pinned & (_prev(free, False) | _next(free, False))) | end
    rank = running_count(knot) - 1  # index of the last knot at or before t
    count = rank[-1] + 1
    ok = count <= k_max
    col = lax.broadcasted_iota(jnp.int32, pinned.shape, 1)
    slot = jnp.where(knot, jnp.minimum(rank, k_max), k_max)
    # Unused slots repeat the last sample: zero-width gaps with w = 0, inert in the system.
    pos = jnp.full((k_max + 1, n_cols), t_len - 1, jnp.int32).at[slot, col].set(
        t_idx, mode="drop")[:k_max]

    def at(a, offset):
        return jnp.take_along_axis(a, jnp.clip(pos + offset, 0, t_len - 1), axis=0)

    vk, v_m1, v_m2, v_p1, v_p2 = at(v, 0), at(v, -1), at(v, -2), at(v, 1), at(v, 2)
    left_free = at(free, -1) & (pos > 0)
    right_free = at(free, 1) & (pos < t_len - 1)
    p_prev = jnp.concatenate([pos[:1], pos[:-1]])
    p_next = jnp.concatenate([pos[1:], pos[-1:]])
    v_prev = jnp.concatenate([vk[:1], vk[:-1]])
    v_next = jnp.concatenate([vk[1:], vk[-1:]])
    n = jnp.where(left_free, (pos - p_prev).astype(dt), 1.0)
    m = jnp.where(right_free, (p_next - pos).astype(dt), 1.0)
    slope_l = jnp.where(left_free, (vk - v_prev) / n, vk - v_m1)
    slope_r = jnp.where(right_free, (v_next - vk) / m, v_p1 - vk)
    inert = (pos == 0) | (pos == t_len - 1)
    a = jnp.where(inert | ~left_free, 0.0, n - 1.0 / n)
    c = jnp.where(inert | ~right_free, 0.0, m - 1.0 / m)
    b = jnp.where(inert, 6.0, 2.0 * (n + m) + 1.0 / n + 1.0 / m)
    r = jnp.where(inert, 0.0, 6.0 * (slope_r - slope_l))
    # Second differences at the knots; only as many rows as the block's largest knot count.
    wk = _tridiagonal(a, b, c, r, jnp.minimum(jnp.max(count), k_max) if trim else None)

    # Multipliers at the knots: (w_{p-1} - w_p) + (w_{p+1} - w_p), where a free neighbour's
    # w is interpolated towards the next knot (a kink of the linear w) and a pinned one's is
    # the next knot's (runs of two) or the bounds' own second difference (longer runs).
    w_prev = jnp.concatenate([wk[:1], wk[:-1]])
    w_next = jnp.concatenate([wk[1:], wk[-1:]])
    run_l = v_m2 - 2.0 * v_m1 + vk
    run_r = vk - 2.0 * v_p1 + v_p2
    nbr_l = jnp.where(left_free | (p_prev == pos - 1), w_prev, run_l)
    nbr_r = jnp.where(right_free | (p_next == pos + 1), w_next, run_r)
    gk = jnp.where(inert, 0.0, (nbr_l - wk) / n + (nbr_r - wk) / m)

    # Free samples: the closed-form cubic of their gap (from knot `seg` to knot `seg + 1`).
    seg = jnp.clip(rank, 0, k_max - 1)
    n_seg = jnp.maximum(p_next - pos, 1).astype(dt)
    s1 = (n_seg - 1.0) * ((2.0 * n_seg - 1.0) * wk + (n_seg + 1.0) * w_next) / 6.0
    slope = (v_next - vk - s1) / n_seg
    dw = (w_next - wk) / n_seg
    # One gather of the gap's five coefficients (K, N, 5) per sample, not five.
    table = jnp.stack([pos.astype(dt), vk, slope, wk, dw], axis=-1)
    flat = seg * n_cols + lax.broadcasted_iota(jnp.int32, seg.shape, 1)
    c = jnp.take(table.reshape(k_max * n_cols, 5), flat, axis=0, mode="clip")  # (T, N, 5)
    rr = t_idx.astype(dt) - c[..., 0]
    delta_free = (c[..., 1] + rr * c[..., 2] + c[..., 3] * rr * (rr - 1.0) * 0.5
                  + c[..., 4] * (rr * rr * rr - rr) / 6.0)
    delta = jnp.where(pinned, v, delta_free)

    # The multiplier tolerance's size: that of w at the knots, or of delta where a stencil
    # (16 rounded terms) gives the multipliers of pins inside runs of three or more.
    inner = jnp.any(pinned & ~knot, axis=0)
    w_size = jnp.where(inner, -1.0, jnp.max(jnp.abs(wk), axis=0))
    return delta, knot, seg, pos, gk, w_size, ok


def pinned_values(lower: Array, upper: Array, fixed: Array, at_lower: Array,
                  at_upper: Array) -> tuple[Array, Array]:
    """``(pinned, v)``: the pinned mask of a face and its samples' bound values (0 elsewhere)."""
    pinned = fixed | at_lower | at_upper
    return pinned, jnp.where(at_upper, upper, jnp.where(pinned, lower, 0.0))


def solve_face(lower: Array, upper: Array, fixed: Array, at_lower: Array, at_upper: Array,
               max_knots: int = 32, differentiable: bool = False) -> FaceSolution:
    """The optimum of the face that pins ``fixed``, ``at_lower`` and ``at_upper`` samples.

    Args:
        lower, upper: ``(T, N)`` offset-form bounds (0 at the endpoints).
        fixed: ``(T, N)`` bool, samples pinned by the problem (endpoints, ``lower == upper``).
        at_lower, at_upper: ``(T, N)`` bool, samples pinned at that bound.
        max_knots: knots per column the spline solve handles (static); columns with more
            are not solved (``exact`` False, never certified).
        differentiable: reverse-mode differentiable in the bound values (a fixed-length
            knot loop instead of one as long as the block's largest knot count).

    Returns:
        :class:`FaceSolution`.
    """
    pinned, v = pinned_values(lower, upper, fixed, at_lower, at_upper)
    delta, knot, gap, knots, gk, w_size, ok = _spline_face(pinned, v, max_knots,
                                                           trim=not differentiable)
    eps = jnp.finfo(delta.dtype).eps
    t_len = delta.shape[0]
    size = jnp.max(jnp.abs(delta), axis=0)
    size = jnp.where(size > 0, size, jnp.finfo(delta.dtype).tiny)
    violation_tol = ROUNDING * eps * size
    # Knot multipliers are differences of the solved second differences w; the stencil of
    # samples inside long runs of pins sums 16 rounded terms of delta's size.
    multiplier_tol = ROUNDING * eps * jnp.where(w_size < 0, 16.0 * size,
                                                w_size + size / t_len ** 2)
    return FaceSolution(delta, knot, gap, knots, gk, violation_tol, multiplier_tol, ok)


def multipliers(face: FaceSolution, pinned: Array) -> Array:
    """``(T, N)`` the gradient ``D2^T D2 delta`` at the ``pinned`` samples (0 at free ones and
    at the ends): the knots' from the solve, the others' by the five-point stencil."""
    t_len = pinned.shape[0]
    idx = jnp.arange(t_len)[:, None]
    end = (idx == 0) | (idx == t_len - 1)
    inner = jnp.where(pinned & ~face.knot, D2_COLUMNS.normal_mv(face.delta), 0.0)
    return jnp.where(end, 0.0, jnp.where(face.knot, gather_columns(face.knot_multiplier, face.gap),
                                         inner))


class Verdict(NamedTuple):
    """Result of :func:`check`, per column.

    Attributes:
        optimal: ``(N,)`` bool: free samples within their bounds and multipliers of the
            right sign (to rounding).
        release_lower, release_upper: ``(T, N)`` bool, pins whose multiplier has the wrong sign.
        knot_wrong: ``(K, N)`` how wrong each knot's multiplier is (``-inf`` where right).
        violation: ``(T, N)`` how far each free sample is beyond a bound (``-inf`` inside).
        beyond_upper: ``(T, N)`` bool, the violated bound is the upper one.
    """

    optimal: Array
    release_lower: Array
    release_upper: Array
    knot_wrong: Array
    violation: Array
    beyond_upper: Array


def check(problem: BoxQP, fixed: Array, at_lower: Array, at_upper: Array,
          face: FaceSolution) -> Verdict:
    """The KKT conditions of a face optimum: primal feasibility of its free samples and the
    signs of its multipliers, each to the face's rounding tolerance. Knot multipliers are
    checked where the solve left them (one value per knot); pins inside longer runs (rare)
    by their stencil."""
    lo, hi = problem.lower, problem.upper
    free = ~(fixed | at_lower | at_upper)
    d = face.delta
    below = jnp.where(free & jnp.isfinite(lo), lo - d, -jnp.inf)
    above = jnp.where(free & jnp.isfinite(hi), d - hi, -jnp.inf)
    violation = jnp.maximum(below, above)
    gtol = face.multiplier_tol[None, :]
    gk = face.knot_multiplier
    side_lo = jnp.take_along_axis(at_lower, face.knots, axis=0)
    side_hi = jnp.take_along_axis(at_upper, face.knots, axis=0)
    wrong = jnp.where(side_lo, -gk, jnp.where(side_hi, gk, -jnp.inf))
    wrong = jnp.where(wrong > gtol, wrong, -jnp.inf)
    knot_release = gather_columns(wrong > gtol, face.gap) & face.knot
    release_lower = knot_release & at_lower
    release_upper = knot_release & at_upper
    inner = (at_lower | at_upper) & ~face.knot

    def inner_release(args):
        rl, ru = args
        g = D2_COLUMNS.normal_mv(d)
        return rl | (inner & at_lower & (g < -gtol)), ru | (inner & at_upper & (g > gtol))

    release_lower, release_upper = lax.cond(jnp.any(inner), inner_release, lambda a: a,
                                            (release_lower, release_upper))
    optimal = (jnp.all(violation <= face.violation_tol[None, :], axis=0)
               & ~jnp.any(release_lower | release_upper, axis=0) & face.exact)
    return Verdict(optimal, release_lower, release_upper, wrong, violation, above > below)


def face_of(problem: BoxQP, delta: Array) -> tuple[Array, Array, Array]:
    """``(fixed, at_lower, at_upper)``: the face a trajectory identifies (samples exactly on
    a bound are pinned there)."""
    lo, hi = problem.lower, problem.upper
    fixed = lo == hi
    at_lower = (delta == lo) & ~fixed
    at_upper = (delta == hi) & ~fixed & ~at_lower
    return fixed, at_lower, at_upper


def certify(problem: BoxQP, delta: Array, max_knots: int = 32) -> Array:
    """The library's certificate of any backend's answer, ``(N,)`` bool.

    True iff ``delta`` is within :data:`DISTANCE_TOL` (relative to the solution's size) of
    the optimum of the face it identifies, and that optimum satisfies the KKT conditions
    (:func:`check`).
    """
    fixed, at_lower, at_upper = face_of(problem, delta)
    face = solve_face(problem.lower, problem.upper, fixed, at_lower, at_upper, max_knots)
    verdict = check(problem, fixed, at_lower, at_upper, face)
    size = face.violation_tol / (ROUNDING * jnp.finfo(delta.dtype).eps)
    close = jnp.max(jnp.abs(delta - face.delta), axis=0) <= DISTANCE_TOL * size
    return verdict.optimal & close


def kkt_residual(delta: Array, lower: Array, upper: Array, scale: Array) -> Array:
    """Scaled projected-gradient norm (informative; the certificate is :func:`certify`).

    ``max_t |delta_t - clip(delta_t - g_t / 16, lower_t, upper_t)| / scale`` with
    ``g = D2^T D2 delta`` (16 bounds the norm of ``D2^T D2``): 0 exactly at the optimum.

    Args:
        delta, lower, upper: ``(T, N)``.
        scale: ``(N,)`` positive.

    Returns:
        ``(N,)``.
    """
    g = D2_COLUMNS.normal_mv(delta)
    step = delta - jnp.clip(delta - g / 16.0, lower, upper)
    return jnp.max(jnp.abs(step), axis=0) / scale


__all__ = ["DISTANCE_TOL", "ROUNDING", "FaceSolution", "Verdict", "certify", "check", "face_of",
           "gather_columns", "kkt_residual", "multipliers", "pinned_values", "running_count",
           "solve_face"]
