"""Obstacle avoidance, the paper's Algorithm 2 (section 2.3, Fig. 3), vectorized.

Per query, obstacle and *crossing* (a maximal run of consecutive samples that are inside
the obstacle or end a segment that cuts it), all at once:

1. ``t_o1`` / ``t_o2`` = the free samples just before / after the crossing (lines 2-3);
   ``v_1``, ``v_2`` their offsets from the center (lines 5-6).
2. The safe radius ``r_sel = max(|v_1|, |v_2|)`` (lines 7-12), rotated from the direction
   of ``v_1`` to that of ``v_2`` over the ``N = t_o2 - t_o1`` steps of the crossing, in the
   plane of ``v_1`` and ``v_2`` (lines 13-17): sample ``t_o1 + i`` gets the *corner*
   ``c + rho u_i`` with ``u_i = cos(i theta / N) v_1/|v_1| + sin(i theta / N) e``, ``e``
   the unit vector of that plane perpendicular to ``v_1`` and ``theta`` the angle between
   ``v_1`` and ``v_2`` (line 14).
3. Each corner becomes per-dimension bounds (lines 18-24): ``L_t^j = c^j + rho u^j`` where
   ``u^j >= 0``, else ``U_t^j = c^j + rho u^j``. Every point of that orthant box is at least
   ``rho`` from the center, so a sample that satisfies its bounds is free.
4. The window ``[t_o1 - w, t_o2 + w]`` (lines 26-27) is re-solved with the exact solver
   (line 29): every sample outside the windows is pinned (``lower == upper == x``), so the
   whole batch is one fixed-shape bounded MTM problem. By default (``window=None``)
   ``w = N``, the crossing's own length: no parameter to tune (see :func:`avoid`).
5. Repeat (a second obstacle, or the re-solve pushing into another part of the same one)
   until every sample and every segment is free, within ``max_iterations``. Corners of
   earlier rounds stay in force (a new crossing of the same obstacle replaces the corners
   of its own samples).
6. Two obstacles closer than the samples are apart make their crossings touch, and their
   corners then ask one sample for opposite sides (``lower > upper``). Such a pair is
   replaced, for that query, by its smallest enclosing sphere and the query restarts:
   free of that sphere means free of both (``AvoidResult.merges`` counts these).
7. Where an obstacle's corners conflict with the user's bounds (the detour would leave the
   workspace), that obstacle is gone around the other way (rotation angle
   ``theta - 2 pi``), once per obstacle; if that conflicts too, the query is reported
   as "no room".

Differences from the paper, and why:

- The side of each bound follows the sign of the rotated vector ``u^j`` (the paper uses the
  sign of ``X^j - c^j``). The two agree whenever the sample lies in the orthant of its
  corner; where they differ, the paper's box would contain points of the obstacle, ours
  never does.
- ``t_o1`` and ``t_o2`` themselves get corners too, at their own offset: they may move
  outwards but not in. (Pushing them out to ``rho`` would ask for room that a gap between
  two obstacles may not have.)
- Segments: for consecutive corners ``a = rho u``, ``b = rho u'`` every point of a segment
  between their two boxes is at least ``rho kappa`` from the center, with
  ``kappa = |(min(|u^j|, |u'^j|) if u^j u'^j > 0 else 0)_j|``. For unit vectors an angle
  ``phi`` apart the smallest ``kappa`` is ``sqrt(1 - sin phi)`` (derived in 2-D, where the
  worst pair straddles a diagonal; the same minimum was found numerically in 3-D over 2e5
  random pairs per angle). Consecutive corners of a crossing are ``phi = |theta| / N``
  apart, so the radius is ``rho = max(r_sel, r) (1 + 1e-9) / sqrt(1 - sin phi)`` (the
  factor capped at ``max_inflation``): segments between bounded samples are then free too.
  The ``1e-9`` keeps bound samples strictly outside despite rounding.
- The window re-solve keeps the second differences centred on the window's end samples in
  the cost (the paper's sub-problem drops them), so the re-solved part joins the rest with
  continuous velocity instead of a kink.

Guarantee. :class:`AvoidResult` ``converged`` is True for a query only if every sample and
every segment between consecutive samples is at distance ``>= radius + margin`` from every
obstacle (checked exactly on the final trajectory, not inferred from the bounds), the
endpoints are exactly the requested ones, the user's bounds hold, and every solve
converged. Anything else is ``converged = False`` with a :data:`STATUS` reason. The
continuous-time path between samples is the polyline through them.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from mtm_jax import _validate as v
from mtm_jax.obstacles import Spheres, _clearance, _segment_distances, check_spheres

#: ``AvoidResult.status`` codes and their meanings.
STATUS = {
    0: "ok: collision-free (samples and segments), within bounds, every solve converged",
    1: "no room: the obstacle bounds conflict with another obstacle's or with the user's "
       "bounds (lower > upper for some sample)",
    2: "iteration limit: still colliding after max_iterations rounds",
    3: "solver: a bounded solve did not converge",
}
OK, NO_ROOM, ITERATION_LIMIT, SOLVER_FAILED = 0, 1, 2, 3

_ROUNDING = 1e-9  # relative outward nudge of every corner (see the module docstring)


class AvoidResult(NamedTuple):
    """Result of :func:`avoid` and of ``morph_batch(..., obstacles=...)``.

    The first six fields are those of :class:`mtm_jax.MorphResult` (same shapes and
    meaning), so code written for ``morph_batch`` keeps working.

    Attributes:
        x: ``(B, T, D)`` float64 trajectories; endpoints exactly as given.
        cost: ``(B, D)`` pattern cost J of eq. (2) against the demos.
        converged: ``(B, D)`` bool: the query's ``status`` is ok (collision-free, within
            bounds, every solve converged); the same value in every dimension of a query.
        kkt_residual: ``(B, D)`` of the last solve of each query (0 if never re-solved).
        iterations: ``(B, D)`` int32 solver iterations summed over all rounds.
        max_violation: ``(B, D)`` largest violation of the user's bounds, units of x.
        collision_free: ``(B,)`` bool: every sample and segment is at least
            ``radius + margin`` from every obstacle.
        clearance: ``(B,)`` smallest ``distance - radius`` over samples, segments and
            obstacles (``+inf`` if every obstacle is inert), units of x.
        status: ``(B,)`` int32, a key of :data:`STATUS`.
        rounds: ``(B,)`` int32 Algorithm 2 rounds (re-solves and restarts) the query
            needed.
        merges: ``(B,)`` int32 pairs of obstacles that were too close to pass between and
            were avoided together as their enclosing sphere.
        safe_radii: ``(B, K)`` the largest safe radius ``rho`` Algorithm 2 bounded the
            trajectory with around each obstacle (the paper's Fig. 6a cyan circle); 0 where
            the obstacle was never crossed, NaN for queries with merged obstacles.
    """

    x: Array
    cost: Array
    converged: Array
    kkt_residual: Array
    iterations: Array
    max_violation: Array
    collision_free: Array
    clearance: Array
    status: Array
    rounds: Array
    merges: Array
    safe_radii: Array

    def reason(self, query: int) -> str:
        """The :data:`STATUS` text of one query."""
        return STATUS[int(np.asarray(self.status)[query])]


# --------------------------------------------------------------------------- geometry

def _shift(a: Array, k: int, fill) -> Array:
    """``a`` shifted along axis 2 (time) by ``k`` (+1: a[t-1] at t), filled with ``fill``."""
    pad = jnp.full(a.shape[:2] + (abs(k),) + a.shape[3:], fill, a.dtype)
    if k > 0:
        return jnp.concatenate([pad, a[:, :, :-k]], axis=2)
    return jnp.concatenate([a[:, :, -k:], pad], axis=2)


def _collision_masks(x, centers, radii):
    """``inside (B,K,T)``, ``seg_hit (B,K,T-1)`` collisions of samples and segments."""
    rb = radii[:, :, None]
    inside = jnp.linalg.norm(x[:, None] - centers[:, :, None], axis=-1) < rb
    seg_hit = _segment_distances(x, centers) < rb
    return inside, seg_hit


@jax.jit
def _colliding(x, centers, radii):
    inside, seg_hit = _collision_masks(x, centers, radii)
    return jnp.any(inside, axis=(1, 2)) | jnp.any(seg_hit, axis=(1, 2))


def _unit(a, axis=-1):
    n = jnp.linalg.norm(a, axis=axis, keepdims=True)
    return a / jnp.where(n > 0, n, 1.0), n[..., 0]


@partial(jax.jit, static_argnames=("window", "max_inflation"))
def _plan(x, centers, radii, corners, user_lo, user_hi, flip, window, max_inflation):
    """One round of Algorithm 2 for a chunk of queries.

    Args:
        x: ``(C, T, D)`` current trajectories.
        centers, radii: ``(C, K, D)``, ``(C, K)`` (radii include the margin; 0 = inert).
        corners: ``(C, K, T, D)`` corners of earlier rounds, NaN where none.
        user_lo, user_hi: ``(C, T, D)`` the user's bounds (+-inf where none).
        flip: ``(C, K)`` bool: go around obstacle ``k`` the other way (rotation angle
            ``theta - 2 pi`` instead of ``theta``).
        window: the window margin ``w`` in samples, or ``-m`` for ``w = m N`` (``m`` times
            each crossing's length ``N = t_o2 - t_o1``).
        max_inflation: the largest segment inflation ``1 / kappa_min``.

    Returns:
        ``(lower, upper, corners, conflict, pair, safe)``: ``(C, T, D)`` bounds of the
        re-solve (pins outside the windows), the updated corners, ``(C,)`` bool where some
        ``lower > upper`` (those queries' bounds are replaced by pins), ``(C, 2)`` the
        two obstacles whose corners conflict first (``(k, -1)`` where obstacle ``k``
        conflicts with the user's bounds, ``(-1, -1)`` for none), and ``(C, K)`` the
        largest safe radius ``rho`` used.
    """
    c, t, d = x.shape
    k = centers.shape[1]
    dt = x.dtype
    inside, seg_hit = _collision_masks(x, centers, radii)
    no = jnp.zeros((c, k, 1), bool)
    involved = inside | jnp.concatenate([no, seg_hit], 2) | jnp.concatenate([seg_hit, no], 2)
    idx = jnp.arange(t)
    idx_b = jnp.broadcast_to(idx, involved.shape)
    start = involved & ~_shift(involved, 1, False)
    end = involved & ~_shift(involved, -1, False)
    rs = lax.cummax(jnp.where(start, idx_b, -1), axis=2)
    re = jnp.flip(lax.cummin(jnp.flip(jnp.where(end, idx_b, t), 2), axis=2), 2)
    to1 = jnp.where(involved, jnp.maximum(rs - 1, 0), 0)  # lines 2-3 (clipped at the ends)
    to2 = jnp.where(involved, jnp.minimum(re + 1, t - 1), 1)

    p = x[:, None] - centers[:, :, None]  # (C, K, T, D)
    v1 = jnp.take_along_axis(p, to1[..., None], axis=2)  # lines 5-6
    v2 = jnp.take_along_axis(p, to2[..., None], axis=2)
    u1, r1 = _unit(v1)
    u2, r2 = _unit(v2)
    cos = jnp.clip(jnp.sum(u1 * u2, -1), -1.0, 1.0)
    theta = jnp.arccos(cos)  # line 14
    theta = jnp.where(flip[:, :, None], theta - 2.0 * jnp.pi, theta)
    # The rotation plane (line 17's axis n = v1 x v2, in any D): e is perpendicular to u1.
    # With v1, v2 (anti)parallel, use the side where the crossing's middle sample lies,
    # else any axis.
    e, ne = _unit(u2 - cos[..., None] * u1)
    mid = jnp.take_along_axis(p, ((to1 + to2) // 2)[..., None], axis=2)
    m_perp, nm = _unit(mid - jnp.sum(mid * u1, -1, keepdims=True) * u1)
    axis = jax.nn.one_hot(jnp.argmin(jnp.abs(u1), -1), d, dtype=dt)
    a_perp, _ = _unit(axis - jnp.sum(axis * u1, -1, keepdims=True) * u1)
    m_ok = nm > 1e-9 * jnp.linalg.norm(mid, axis=-1)
    e = jnp.where((ne > 1e-9)[..., None], e, jnp.where(m_ok[..., None], m_perp, a_perp))

    n = (to2 - to1).astype(dt)
    s = (idx - to1).astype(dt) / n
    ang = (s * theta)[..., None]
    u_t = jnp.cos(ang) * u1 + jnp.sin(ang) * e
    # Segments: consecutive corners are |theta| / N apart; 1 / sqrt(1 - sin(step)) is the
    # worst-case segment inflation kappa for that step (module docstring).
    step = jnp.minimum(jnp.abs(theta) / n, 0.5 * jnp.pi)
    inflation = jnp.minimum(1.0 / jnp.sqrt(jnp.maximum(1.0 - jnp.sin(step), 0.0)),
                            max_inflation)
    rb = radii[:, :, None]
    rho = jnp.maximum(jnp.maximum(r1, r2), rb) * (1.0 + _ROUNDING) * inflation

    # The free neighbours t_o1 / t_o2 are kept at least as far out as they are: a corner on
    # their own offset (pushing them out to rho would ask for room that a gap between two
    # obstacles may not have).
    left = _shift(involved, -1, False) & ~involved  # t_o1 of the crossing at t + 1
    right = _shift(involved, 1, False) & ~involved  # t_o2 of the crossing at t - 1
    corner = centers[:, :, None] + jnp.where(involved[..., None], rho[..., None] * u_t, p)
    pinned = (user_lo == user_hi).any(-1)
    boundable = (idx > 0) & (idx < t - 1) & ~pinned[:, None, :]
    new = (involved | left | right) & boundable
    corners = jnp.where(new[..., None], corner, corners)

    # Windows [t_o1 - w, t_o2 + w] (lines 26-27): sample t is in one if a crossing at or
    # before t reaches t on the right, or one at or after t reaches it on the left.
    w = (to2 - to1) * (-window) if window < 0 else jnp.full_like(to1, window)
    reach_r = lax.cummax(jnp.where(involved, to2 + w, -1), axis=2)
    reach_l = jnp.flip(lax.cummin(jnp.flip(jnp.where(involved, to1 - w, t), 2), axis=2), 2)
    free = jnp.any((reach_r >= idx) | (reach_l <= idx), axis=1)
    free = free & (idx > 0) & (idx < t - 1)

    has = ~jnp.isnan(corners[..., :1])
    off = corners - centers[:, :, None]
    lo_k = jnp.where(has & (off >= 0), corners, -jnp.inf)  # (C, K, T, D)
    hi_k = jnp.where(has & (off < 0), corners, jnp.inf)
    lo_obs, hi_obs = jnp.max(lo_k, axis=1), jnp.min(hi_k, axis=1)
    lower = jnp.where(free[..., None], jnp.maximum(user_lo, lo_obs), x)
    upper = jnp.where(free[..., None], jnp.minimum(user_hi, hi_obs), x)
    bad = lower > upper
    conflict = jnp.any(bad, axis=(1, 2))
    # The obstacles behind the first conflict: two obstacles, else one and the user's bounds.
    k_lo = jnp.argmax(jnp.moveaxis(lo_k, 1, -1).reshape(c, t * d, k), axis=-1)
    k_hi = jnp.argmin(jnp.moveaxis(hi_k, 1, -1).reshape(c, t * d, k), axis=-1)
    rows = jnp.arange(c)
    clash = (bad & (lo_obs > hi_obs)).reshape(c, -1)
    first = jnp.argmax(clash, axis=1)
    pair = jnp.stack([k_lo[rows, first], k_hi[rows, first]], axis=1)
    by_lo = (bad & (lo_obs > user_hi)).reshape(c, -1)
    by_hi = (bad & (hi_obs < user_lo)).reshape(c, -1)
    f_lo, f_hi = jnp.argmax(by_lo, axis=1), jnp.argmax(by_hi, axis=1)
    one = jnp.where(jnp.any(by_lo, axis=1), k_lo[rows, f_lo], k_hi[rows, f_hi])
    single = jnp.stack([one, jnp.full_like(one, -1)], axis=1)
    pair = jnp.where(jnp.any(clash, axis=1)[:, None], pair,
                     jnp.where((jnp.any(by_lo, axis=1) | jnp.any(by_hi, axis=1))[:, None],
                               single, -1)).astype(jnp.int32)
    lower = jnp.where(conflict[:, None, None], x, lower)
    upper = jnp.where(conflict[:, None, None], x, upper)
    safe = jnp.max(jnp.where(involved, rho, 0.0), axis=2)
    return lower, upper, corners, conflict, pair, safe


@jax.jit
def _final_metrics(x, demos, centers, radii, margin_radii, user_lo, user_hi):
    d2x = x[:, :-2] - 2.0 * x[:, 1:-1] + x[:, 2:]
    d2d = demos[:, :-2] - 2.0 * demos[:, 1:-1] + demos[:, 2:]
    cost = jnp.sum((d2d - d2x) ** 2, axis=1)
    viol = jnp.maximum(jnp.max(user_lo - x, axis=1), jnp.max(x - user_hi, axis=1))
    viol = jnp.maximum(viol, 0.0)
    inert = radii <= 0
    clear = _clearance(x, centers, jnp.where(inert, -jnp.inf, radii))
    free = _clearance(x, centers, jnp.where(inert, -jnp.inf, margin_radii)) >= 0.0
    return cost, viol, clear, free


# --------------------------------------------------------------------------- host side

class _Options(NamedTuple):
    window: int
    margin: float
    max_iterations: int
    max_inflation: float
    solver: object
    chunk_size: int


def _check_options(window, margin, max_iterations, max_inflation, chunk_size, solver):
    from mtm_jax.solvers import resolve_solver

    if window is not None and (isinstance(window, bool) or not isinstance(window, (int, np.integer))
                               or window < 0):
        raise ValueError(f"window: expected None (w = the crossing's length) or an integer "
                         f"w >= 0 (samples on each side of a crossing), got {window!r}")
    for name, val, low in (("max_iterations", max_iterations, 1), ("chunk_size", chunk_size, 1)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < low:
            raise ValueError(f"{name}: expected an integer >= {low}, got {val!r}")
    if not (isinstance(margin, (int, float, np.floating, np.integer)) and np.isfinite(margin)
            and margin >= 0):
        raise ValueError(f"margin: expected a finite number >= 0 (units of x), got {margin!r}")
    if not (isinstance(max_inflation, (int, float, np.floating)) and np.isfinite(max_inflation)
            and max_inflation >= 1):
        raise ValueError(f"max_inflation: expected a finite number >= 1, got {max_inflation!r}")
    return _Options(-1 if window is None else int(window), float(margin), int(max_iterations),
                    float(max_inflation), resolve_solver(solver), int(chunk_size))


def _check_pinned_free(x, pinned, centers, radii, names=("x", "x", "x")):
    """Raise if a sample that cannot move (an endpoint or a pinned sample) lies inside an
    obstacle. ``names``: how to call the start, the goal and a pinned sample's array."""
    dist = np.linalg.norm(x[:, None] - centers[:, :, None], axis=-1)  # (B, K, T)
    bad = (dist < radii[:, :, None]) & pinned[:, None, :]
    if bad.any():
        q, kk, t = v.first_index(bad)
        last = x.shape[1] - 1
        label = (f"the start {names[0]}[{q}]" if t == 0 else f"the goal {names[1]}[{q}]"
                 if t == last else f"the pinned sample (lower == upper) {names[2]}[{q}, {t}]")
        raise ValueError(
            f"obstacles: {label} = {x[q, t].tolist()} lies inside obstacle {kk} (distance "
            f"{dist[q, kk, t]:.6g} < radius + margin {radii[q, kk]:.6g}); it cannot move, so "
            f"no trajectory avoids the obstacle ({int(bad.any(axis=(1, 2)).sum())} queries "
            "affected)"
        )


def _check_pinned(x, lo, hi, centers, radii, margin, names):
    pinned = (lo == hi).all(-1)
    pinned[:, 0] = pinned[:, -1] = True
    _check_pinned_free(x, pinned, centers, np.where(radii > 0, radii + margin, 0.0), names)


def _bounds_arrays(lower, upper, shape):
    lo = np.full(shape, -np.inf) if lower is None else np.array(
        v.broadcast_bound("lower", lower, shape))
    hi = np.full(shape, np.inf) if upper is None else np.array(
        v.broadcast_bound("upper", upper, shape))
    bad = lo > hi
    if bad.any():
        idx = v.first_index(bad)
        raise ValueError(f"lower > upper at {v.index_str(idx)}: {lo[idx]} > {hi[idx]} (infeasible)")
    return lo, hi


def _chunks(indices: np.ndarray, size: int):
    """Fixed-size chunks of ``indices``; the last one padded with its last index."""
    for s in range(0, len(indices), size):
        part = indices[s:s + size]
        yield part, np.concatenate([part, np.full(size - len(part), part[-1])])


def _enclosing(c1, r1, c2, r2):
    """The smallest spheres containing spheres ``(c1, r1)`` and ``(c2, r2)``, row-wise.

    Args: ``c1, c2`` ``(M, D)``; ``r1, r2`` ``(M,)``. Returns ``(centers (M, D), radii (M,))``.
    """
    dist = np.linalg.norm(c2 - c1, axis=-1)
    big = 0.5 * (dist + r1 + r2)
    along = (big - r1) / np.where(dist > 0, dist, 1.0)
    center = c1 + along[:, None] * (c2 - c1)
    first_holds = dist + r2 <= r1
    second_holds = dist + r1 <= r2
    center = np.where(first_holds[:, None], c1, np.where(second_holds[:, None], c2, center))
    radius = np.where(first_holds, r1, np.where(second_holds, r2, big))
    return center, radius


def _plan_flipping(x, centers, radii, corners, lo, hi, opts: _Options, n: int):
    """:func:`_plan` for a chunk (first ``n`` rows are real); where an obstacle's corners
    conflict with the user's bounds, go around that obstacle the other way and plan again
    (at most once per obstacle and query)."""
    k = radii.shape[1]
    flip = np.zeros(radii.shape, bool)
    out = [np.array(a)[:n] for a in _plan(x, centers, radii, corners, lo, hi, flip, opts.window,
                                          opts.max_inflation)]
    for _ in range(k):
        conflict, pair = out[3], out[4]
        rows = np.flatnonzero(conflict & (pair[:, 0] >= 0) & (pair[:, 1] < 0))
        rows = rows[~flip[rows, pair[rows, 0]]]
        if len(rows) == 0:
            break
        flip[rows, pair[rows, 0]] = True
        trial = [np.asarray(a)[:n] for a in _plan(x, centers, radii, corners, lo, hi, flip,
                                                  opts.window, opts.max_inflation)]
        for acc, val in zip(out, trial):
            acc[rows] = val[rows]
    return out


def _run(x, demos, centers, radii, lo, hi, opts: _Options, status, kkt, iters):
    """The rounds of Algorithm 2 over all queries (a host loop over rounds and fixed-size
    chunks of the queries that still collide; each chunk is one batched plan and solve).

    Where two obstacles' corners conflict on a sample (their crossings touch: the gap
    between them is narrower than the samples are apart), the query restarts from its
    initial trajectory with the pair replaced by its smallest enclosing sphere: being free
    of it implies being free of both. Returns ``x, solver_ok, rounds, merges, safe_radii``.
    """
    from mtm_jax.morph import morph_batch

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
    todo = np.flatnonzero(status == OK)
    with jax.enable_x64(True):
        for rnd in range(opts.max_iterations + 1):
            hit = np.zeros(len(todo), bool)
            for j, (part, idx) in enumerate(_chunks(todo, size)):
                flags = np.asarray(_colliding(x[idx], c_work[idx], r_work[idx]))
                hit[j * size: j * size + len(part)] = flags[: len(part)]
            todo = todo[hit]
            if len(todo) == 0:
                break
            if rnd == opts.max_iterations:
                status[todo] = ITERATION_LIMIT
                break
            keep = np.ones(len(todo), bool)
            for j, (part, idx) in enumerate(_chunks(todo, size)):
                n = len(part)
                lower, upper, new_corners, conflict, pair, safe = _plan_flipping(
                    x[idx], c_work[idx], r_work[idx], corners[idx], lo[idx], hi[idx], opts, n)
                res = morph_batch(demos[idx], x[idx, 0], x[idx, -1],
                                  _pad(lower, size), _pad(upper, size), solver=opts.solver)
                conv = np.asarray(res.converged)[:n]
                ok = ~conflict & conv.all(axis=1)
                upd = part[~conflict]
                x[upd] = np.asarray(res.x)[:n][~conflict]
                corners[upd] = new_corners[~conflict]
                kkt[upd] = np.asarray(res.kkt_residual)[:n][~conflict]
                iters[upd] += np.asarray(res.iterations)[:n][~conflict]
                rounds[upd] += 1
                safe_radii[upd] = np.maximum(safe_radii[upd], safe[~conflict])
                solver_ok[upd] &= conv[~conflict]
                status[part[~conflict & ~ok]] = SOLVER_FAILED
                keep[j * size: j * size + n] = ok
                # Conflicts between two obstacles: merge them and restart the query.
                merge = conflict & (pair[:, 1] >= 0)
                status[part[conflict & ~merge]] = NO_ROOM
                q, a, bb = part[merge], pair[merge, 0], pair[merge, 1]
                if len(q):
                    cm, rm = _enclosing(c_work[q, a], r_work[q, a], c_work[q, bb], r_work[q, bb])
                    dist = np.linalg.norm(x_init[q] - cm[:, None], axis=-1)  # (M, T)
                    blocked = ((dist < rm[:, None]) & pinned[q]).any(axis=1)
                    c_work[q, a], r_work[q, a], r_work[q, bb] = cm, rm, 0.0
                    x[q] = x_init[q]
                    corners[q] = np.nan
                    safe_radii[q] = 0.0
                    merges[q] += 1
                    rounds[q] += 1
                    status[q[blocked]] = NO_ROOM
                    keep[j * size + np.flatnonzero(merge)] = ~blocked
            todo = todo[keep]
    safe_radii[merges > 0] = np.nan
    return [x, solver_ok, rounds, merges, safe_radii]


def _pad(a: np.ndarray, size: int) -> np.ndarray:
    """Rows of ``a`` padded to ``size`` with copies of its last row."""
    if len(a) == size:
        return a
    return np.concatenate([a, np.repeat(a[-1:], size - len(a), axis=0)])


def _finish(x, demos, centers, radii, lo, hi, opts, status, kkt, iters, solver_ok, rounds,
            merges, safe_radii):
    b, t, d = x.shape
    r_eff = np.where(radii > 0, radii + opts.margin, 0.0)
    with jax.enable_x64(True):
        out = [[] for _ in range(4)]
        size = min(opts.chunk_size, b)
        for part, idx in _chunks(np.arange(b), size):
            vals = _final_metrics(x[idx], demos[idx], centers[idx], radii[idx], r_eff[idx],
                                  lo[idx], hi[idx])
            for acc, val in zip(out, vals):
                acc.append(np.asarray(val)[: len(part)])
        cost, viol, clear, free = (np.concatenate(a) for a in out)
    status = np.where((status == OK) & ~free, ITERATION_LIMIT, status).astype(np.int32)
    ok = (status == OK) & free
    converged = ok[:, None] & solver_ok
    return AvoidResult(x, cost, np.broadcast_to(converged, (b, d)).copy(), kkt,
                       iters.astype(np.int32), viol, free, clear, status, rounds, merges,
                       safe_radii)


def _prepare(x, demos, obstacles, lower, upper):
    x = v.as_float64("x", x)
    if x.ndim != 3:
        raise ValueError(f"x: expected trajectories (B, T, D), got shape {x.shape}")
    b, t, d = x.shape
    if t < 3 or b < 1:
        raise ValueError(f"x: need B >= 1 queries and T >= 3 samples, got shape {x.shape}")
    v.require_finite("x", x)
    demos = v.demos_for(demos, b, t, d)
    spheres = check_spheres(obstacles, b, d)
    lo, hi = _bounds_arrays(lower, upper, (b, t, d))
    return x, demos, spheres, lo, hi


def avoid(x, demos, obstacles: Spheres, lower=None, upper=None, *, window: int | None = None,
          margin: float = 0.0, max_iterations: int = 10, max_inflation: float = 2.0,
          solver="exact", chunk_size: int = 256) -> AvoidResult:
    """Apply Algorithm 2 to given trajectories: re-solve each crossing of an obstacle.

    Queries whose trajectory misses every obstacle are returned unchanged.

    Args:
        x: ``(B, T, D)`` trajectories, ``D >= 2`` (e.g. ``morph_batch(...).x``); their
            endpoints stay fixed, and they must satisfy ``lower``/``upper``.
        demos: ``(B, T, D)`` or one shared ``(T, D)``: the demos the pattern cost compares
            with.
        obstacles: :class:`mtm_jax.Spheres`, ``(K, D)``/``(K,)`` shared or
            ``(B, K, D)``/``(B, K)`` per query.
        lower, upper: the user's bounds, ``None`` or broadcastable to ``(B, T, D)``, as in
            :func:`mtm_jax.morph_batch` (``lower == upper`` pins a sample: it never moves).
        window: the margin ``w`` of line 26: the re-solved window is each crossing
            ``[t_o1, t_o2]`` widened by ``w`` samples on each side. ``None`` (default):
            ``w = N = t_o2 - t_o1``, the crossing's own length, which scales with the
            sampling rate and the obstacle's size, so nothing needs tuning. An integer
            gives ``w`` in samples (``w >= T`` re-solves the whole trajectory). Wider
            windows lower J but spread the detour: on the 300 queries of
            ``configs/fig6a_obstacles.yaml`` (T = 200) median ``J / sum (D2 demo)^2`` and
            median largest deviation from the obstacle-free path (in radii) were 1.92 /
            1.41 for ``w = N``, 1.26 / 1.75 for ``2 N`` and 0.90 / 2.58 for ``4 N``; the
            whole trajectory moves far (a J-cheap, wide, low-curvature deformation).
        margin: safety distance added to every non-zero radius, units of x (default 0:
            touching the obstacle's surface is allowed).
        max_iterations: rounds of Algorithm 2 (default 10; of 10,000 random LASA queries
            with 1-3 obstacles, 95 % needed 1 round and none more than 5).
        max_inflation: cap on the segment inflation ``1 / sqrt(1 - sin phi)`` of the safe
            radius (default 2, reached at ``phi = 48.6`` degrees between consecutive corners:
            a crossing of 3 samples around half the obstacle). Beyond it segments are not
            guaranteed by construction; the final exact check still decides ``converged``.
        solver: the bounded solver (default ``"exact"``), as in ``morph_batch``.
        chunk_size: queries per solver call (fixed shape, one compilation).

    Returns:
        :class:`AvoidResult` (numpy arrays).

    Raises:
        ValueError / TypeError naming the argument: bad shapes or values; ``x`` outside
        its bounds; a start, goal or pinned sample inside an obstacle (before solving).
    """
    opts = _check_options(window, margin, max_iterations, max_inflation, chunk_size, solver)
    x, demos, spheres, lo, hi = _prepare(x, demos, obstacles, lower, upper)
    b, t, d = x.shape
    for name, bad in (("lower", lo > x), ("upper", x > hi)):
        if bad.any():
            idx = v.first_index(bad)
            raise ValueError(f"x: outside its bound {name} at {v.index_str(idx)}: x = {x[idx]}, "
                             f"{name} = {(lo if name == 'lower' else hi)[idx]}")
    centers, radii = (np.asarray(a) for a in spheres)
    _check_pinned(x, lo, hi, centers, radii, opts.margin, ("x", "x", "x"))
    status = np.zeros(b, np.int32)
    kkt = np.zeros((b, d))
    iters = np.zeros((b, d), np.int64)
    x = np.array(x)
    out = _run(x, demos, centers, radii, lo, hi, opts, status, kkt, iters)
    return _finish(out[0], demos, centers, radii, lo, hi, opts, status, kkt, iters, *out[1:])


def morph_avoiding(demos, starts, goals, lower=None, upper=None, *, obstacles: Spheres,
                   solver="exact", window: int | None = None, margin: float = 0.0,
                   max_iterations: int = 10, max_inflation: float = 2.0,
                   chunk_size: int = 256) -> AvoidResult:
    """``morph_batch(..., obstacles=...)``: Algorithm 1, then Algorithm 2 (Algorithm 4,
    lines 1-6).

    Args:
        demos, starts, goals, lower, upper, solver: as in :func:`mtm_jax.morph_batch`.
        obstacles: :class:`mtm_jax.Spheres`.
        window, margin, max_iterations, max_inflation, chunk_size: as in :func:`avoid`.

    Returns:
        :class:`AvoidResult`.

    Raises:
        ValueError: as ``morph_batch`` and :func:`avoid`; a start, goal or pinned sample
            inside an obstacle is reported before anything is solved.
    """
    from mtm_jax.morph import morph_batch

    opts = _check_options(window, margin, max_iterations, max_inflation, chunk_size, solver)
    s = v.as_float64("starts", starts)
    g = v.as_float64("goals", goals)
    if s.ndim != 2 or g.shape != s.shape:
        raise ValueError(f"starts, goals: expected two (B, D) arrays, got {s.shape}, {g.shape}")
    b, d = s.shape
    dm = v.as_float64("demos", demos)
    if dm.ndim not in (2, 3) or dm.shape[-1] != d or dm.shape[-2] < 3:
        raise ValueError(f"demos: expected (B, T, D) or (T, D) with D = {d} and T >= 3, got "
                         f"shape {dm.shape}")
    t = dm.shape[-2]
    # Endpoints and pinned samples inside an obstacle: reported before any solve.
    centers, radii = (np.asarray(a) for a in check_spheres(obstacles, b, d))
    lo, hi = _bounds_arrays(lower, upper, (b, t, d))
    fixed = np.where(lo == hi, lo, 0.0)
    fixed[:, 0], fixed[:, -1] = s, g
    _check_pinned(fixed, lo, hi, centers, radii, opts.margin, ("starts", "goals", "lower"))
    first = morph_batch(demos, starts, goals, lower, upper, solver=opts.solver)
    x, demos_b, _, lo, hi = _prepare(first.x, demos, obstacles, lower, upper)
    status = np.where(np.asarray(first.converged).all(axis=1), OK, SOLVER_FAILED).astype(np.int32)
    kkt = np.array(first.kkt_residual)
    iters = np.array(first.iterations, np.int64)
    x = np.array(x)
    out = _run(x, demos_b, centers, radii, lo, hi, opts, status, kkt, iters)
    out[1] &= np.asarray(first.converged)
    return _finish(out[0], demos_b, centers, radii, lo, hi, opts, status, kkt, iters, *out[1:])


__all__ = ["STATUS", "AvoidResult", "avoid", "morph_avoiding"]
