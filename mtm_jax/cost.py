"""The paper's dissimilarity of two curves (eqs. 1-2) as pure JAX functions."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array


def second_difference(x: Array, axis: int = -2) -> Array:
    """Second differences ``x[t-1] - 2 x[t] + x[t+1]`` for ``t = 1 .. T-2`` along ``axis``.

    Args:
        x: ``(..., T, D)`` trajectories (any leading axes).
        axis: the time axis (default the second to last, as in ``(B, T, D)``).

    Returns:
        ``(..., T-2, D)``: the discrete curvature kappa of eq. (1), in units of x per sample^2.
    """
    n = x.shape[axis]
    head = jax.lax.slice_in_dim(x, 0, n - 2, axis=axis)
    mid = jax.lax.slice_in_dim(x, 1, n - 1, axis=axis)
    tail = jax.lax.slice_in_dim(x, 2, n, axis=axis)
    return head - 2.0 * mid + tail


def _dissimilarity(demos: Array, x: Array) -> Array:
    diff = second_difference(demos) - second_difference(x)
    return jnp.sum(diff * diff, axis=-2)


_dissimilarity_jit = jax.jit(_dissimilarity)


def dissimilarity(demos: Array, x: Array) -> Array:
    """Pattern cost J of eq. (2), per query and dimension.

    ``J = sum_{t=1}^{T-2} ((d_{t-1} - 2 d_t + d_{t+1}) - (x_{t-1} - 2 x_t + x_{t+1}))^2``.

    Args:
        demos: ``(B, T, D)`` demos, or one ``(T, D)`` demo shared by all queries.
        x: ``(B, T, D)`` trajectories (or ``(T, D)`` with a ``(T, D)`` demo).

    Returns:
        ``(B, D)`` (or ``(D,)``) costs in units of x^2 per sample^4; jitted, batched over
        every leading axis, float64 when x64 is enabled (the entry points of this package
        enable it).
    """
    with jax.enable_x64(True):
        demos = jnp.asarray(demos, dtype=jnp.float64)
        x = jnp.asarray(x, dtype=jnp.float64)
        return _dissimilarity_checked(demos, x)


def _dissimilarity_checked(demos: Array, x: Array) -> Array:
    if demos.ndim < 2 or x.ndim < 2:
        raise ValueError(
            f"dissimilarity: demos and x need a time and a dimension axis (..., T, D); "
            f"got demos {demos.shape}, x {x.shape}"
        )
    if demos.shape[-2:] != x.shape[-2:]:
        raise ValueError(
            f"dissimilarity: demos (..., T, D) = {demos.shape} and x {x.shape} "
            "must share T and D"
        )
    if x.shape[-2] < 3:
        raise ValueError(f"dissimilarity: T must be >= 3, got x of shape {x.shape}")
    return _dissimilarity_jit(demos, x)
