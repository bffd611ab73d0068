"""The jitted kernels of obstacle avoidance (Algorithm 2): one planning round for a chunk of
queries, and the final metrics. The algorithm and its guarantees: :mod:`mtm_jax.avoidance`."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import Array, lax

from mtm_jax._problem import bound_violation
from mtm_jax.cost import pattern_cost
from mtm_jax.obstacles import clearance, collision_masks

#: Relative outward nudge of every corner (see the package docstring).
ROUNDING = 1e-9


def _shift(a: Array, k: int, fill) -> Array:
    """``a`` shifted along axis 2 (time) by ``k`` (+1: a[t-1] at t), filled with ``fill``."""
    pad = jnp.full(a.shape[:2] + (abs(k),) + a.shape[3:], fill, a.dtype)
    if k > 0:
        return jnp.concatenate([pad, a[:, :, :-k]], axis=2)
    return jnp.concatenate([a[:, :, -k:], pad], axis=2)


def _unit(a, axis=-1):
    n = jnp.linalg.norm(a, axis=axis, keepdims=True)
    return a / jnp.where(n > 0, n, 1.0), n[..., 0]


@partial(jax.jit, static_argnames=("window", "max_inflation"))
def plan_round(x, centers, radii, corners, user_lo, user_hi, flip, window, max_inflation):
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
    inside, seg_hit = collision_masks(x, centers, radii)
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
    rho = jnp.maximum(jnp.maximum(r1, r2), rb) * (1.0 + ROUNDING) * inflation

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
def final_metrics(x, demos, centers, radii, margin_radii, user_lo, user_hi):
    """Cost J, violation of the user's bounds, clearance and collision-freedom of a chunk."""
    cost = pattern_cost(demos, x)
    viol = bound_violation(x, user_lo, user_hi, axis=1)
    inert = radii <= 0
    clear = clearance(x, centers, jnp.where(inert, -jnp.inf, radii))
    free = clearance(x, centers, jnp.where(inert, -jnp.inf, margin_radii)) >= 0.0
    return cost, viol, clear, free
