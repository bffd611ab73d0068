"""The one interface every MTM solver backend implements.

All backends solve the same box-constrained least-squares problem, one problem per column
of ``(T, N)`` arrays (time leading, so that scans over time read contiguous rows):

    minimize    J(delta) = sum_{t=1}^{T-2} (delta_{t-1} - 2 delta_t + delta_{t+1})^2
    subject to  lower_t <= delta_t <= upper_t,

where ``delta = x - (demo + ramp)`` is the offset of the trajectory from the unconstrained
optimum (the demo plus the linear ramp between the endpoint offsets), so that the demo's
second differences cancel and the problem is well scaled. Fixed samples (the two endpoints,
and any sample with ``lower == upper``) have ``lower_t == upper_t``.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import jax.numpy as jnp
from jax import Array


class BoxQP(NamedTuple):
    """A batch of MTM problems in offset form, time leading.

    Attributes:
        lower: ``(T, N)`` lower bounds on delta, ``-inf`` where unbounded.
        upper: ``(T, N)`` upper bounds on delta, ``+inf`` where unbounded.
        init: ``(T, N)`` the straight line from the new start to the new goal, in offset
            coordinates: the starting point of the paper's Algorithm 1 (line 1).
        scale: ``(N,)`` a positive length scale of each problem (the demo's range in that
            dimension, or 1): tolerances are relative to it.
    """

    lower: Array
    upper: Array
    init: Array
    scale: Array


class SolveOutput(NamedTuple):
    """What a backend returns for a :class:`BoxQP`.

    Attributes:
        delta: ``(T, N)`` the solution offsets.
        converged: ``(N,)`` bool, the backend's own verdict (see each backend).
        iterations: ``(N,)`` int32 iterations the backend spent.
    """

    delta: Array
    converged: Array
    iterations: Array


class Solver(Protocol):
    """A solver backend: an immutable object whose options are its fields."""

    name: str

    def solve(self, problem: BoxQP) -> SolveOutput:  # pragma: no cover - protocol
        ...


def normal_product(delta: Array) -> Array:
    """``D2^T D2 delta`` for ``(T, ...)`` arrays: the gradient of ``J / 2``.

    ``D2`` is the ``(T-2) x T`` second-difference operator, so the result is
    pentadiagonal in ``delta`` with the boundary rows of ``D2^T D2``.
    """
    w = delta[:-2] - 2.0 * delta[1:-1] + delta[2:]
    zero = jnp.zeros_like(delta[:1])
    wp = jnp.concatenate([zero, w, zero], axis=0)  # w_t for t = 0..T-1, zero at the ends
    left = jnp.concatenate([zero, wp[:-1]], axis=0)
    right = jnp.concatenate([wp[1:], zero], axis=0)
    return left - 2.0 * wp + right


def kkt_residual(delta: Array, lower: Array, upper: Array, scale: Array) -> Array:
    """Scaled projected-gradient norm, the optimality certificate of a box QP.

    ``max_t |delta_t - clip(delta_t - g_t / L, lower_t, upper_t)| / scale`` with
    ``g = D2^T D2 delta`` and ``L = 16 >= ||D2^T D2||_2``: zero exactly at the optimum,
    and dimensionless (relative to the problem's length scale).

    Args:
        delta, lower, upper: ``(T, N)``.
        scale: ``(N,)`` positive.

    Returns:
        ``(N,)`` float.
    """
    g = normal_product(delta)
    step = delta - jnp.clip(delta - g / 16.0, lower, upper)
    return jnp.max(jnp.abs(step), axis=0) / scale
