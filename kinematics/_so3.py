"""Rotations in JAX: exponential and logarithm maps of SO(3), safe to differentiate everywhere.

Rotation vectors ``r`` (3,) are axis * angle in rad; matrices ``R`` (3, 3) act on column vectors.
"""

from __future__ import annotations

import jax.numpy as jnp

_SMALL = 1e-12  # squared norm below which the Taylor forms are used


def skew(v):
    """``(..., 3) -> (..., 3, 3)``: the matrix of ``v x .``."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([zero, -z, y], -1),
                      jnp.stack([z, zero, -x], -1),
                      jnp.stack([-y, x, zero], -1)], -2)


def exp(r):
    """Rodrigues' formula: rotation vector ``(..., 3)`` -> rotation matrix ``(..., 3, 3)``."""
    t2 = jnp.sum(r * r, axis=-1)
    small = t2 < _SMALL
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    a = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / jnp.where(small, 1.0, t2))
    K = skew(r)
    eye = jnp.eye(3, dtype=r.dtype)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def right_jacobian_inverse(r):
    """Inverse right Jacobian ``(..., 3, 3)`` of SO(3) at ``r`` ``(..., 3)``:
    ``log(exp(r) exp(d)) = r + Jr^-1(r) d + O(|d|^2)``.

    ``Jr^-1 = I + K / 2 + (1 / t^2 - cot(t / 2) / (2 t)) K^2`` with ``K = skew(r)``, ``t = |r|``
    (Chirikjian, "Stochastic Models, Information Theory, and Lie Groups", vol. 2, 2012).
    """
    t2 = jnp.sum(r * r, axis=-1)
    small = t2 < 1e-6
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    c = jnp.where(small, 1.0 / 12.0 + t2 / 720.0,
                  1.0 / jnp.where(small, 1.0, t2) - 0.5 / (t * jnp.tan(0.5 * t)))
    K = skew(r)
    return jnp.eye(3, dtype=r.dtype) + 0.5 * K + c[..., None, None] * (K @ K)


def quaternion(R):
    """Rotation matrix ``(..., 3, 3)`` -> unit quaternion ``(..., 4)`` as (w, x, y, z), w >= 0.

    Shepperd's method: the largest of the four squared components is taken by a square root,
    the others from off-diagonal sums, so it is accurate for every rotation, also near pi.
    """
    r00, r11, r22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    t = jnp.stack([1.0 + r00 + r11 + r22, 1.0 + r00 - r11 - r22,
                   1.0 - r00 + r11 - r22, 1.0 - r00 - r11 + r22], -1)
    s21, d21 = R[..., 2, 1] + R[..., 1, 2], R[..., 2, 1] - R[..., 1, 2]
    s02, d02 = R[..., 0, 2] + R[..., 2, 0], R[..., 0, 2] - R[..., 2, 0]
    s10, d10 = R[..., 1, 0] + R[..., 0, 1], R[..., 1, 0] - R[..., 0, 1]
    # Each candidate is 4 * (largest component) * q, for the component that t[k] squares.
    cand = jnp.stack([
        jnp.stack([t[..., 0], d21, d02, d10], -1),
        jnp.stack([d21, t[..., 1], s10, s02], -1),
        jnp.stack([d02, s10, t[..., 2], s21], -1),
        jnp.stack([d10, s02, s21, t[..., 3]], -1),
    ], -2)
    k = jnp.argmax(t, axis=-1)
    onehot = (jnp.arange(4) == k[..., None]).astype(R.dtype)
    tk = jnp.sum(onehot * t, -1)  # >= 1 for a rotation: the four t add up to 4
    q = jnp.sum(onehot[..., None] * cand, -2) / (2.0 * jnp.sqrt(jnp.maximum(tk, _SMALL)))[..., None]
    return q * jnp.where(q[..., :1] < 0, -1.0, 1.0)


def log(R):
    """Rotation matrix ``(..., 3, 3)`` -> rotation vector ``(..., 3)`` with angle in [0, pi]."""
    q = quaternion(R)
    w, v = q[..., 0], q[..., 1:]
    s2 = jnp.sum(v * v, -1)
    small = s2 < _SMALL
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    # angle / sin(angle / 2), with angle = 2 atan2(s, w); its limit at s -> 0 is 2 / w.
    w_safe = jnp.where(small, jnp.maximum(w, 0.5), 1.0)
    factor = jnp.where(small, 2.0 / w_safe * (1.0 - s2 / (3.0 * w_safe ** 2)),
                       2.0 * jnp.arctan2(s, w) / s)
    return factor[..., None] * v


def angle(R):
    """Rotation angle ``(...)`` in [0, pi] of ``R`` ``(..., 3, 3)``."""
    q = quaternion(R)
    return 2.0 * jnp.arctan2(jnp.linalg.norm(q[..., 1:], axis=-1), q[..., 0])


def between(a, b):
    """Rotation vector ``(..., 3)`` of the shortest rotation taking unit ``a`` onto unit ``b``.

    Its norm is the angle between them in [0, pi]; for exactly opposite vectors the direction
    is undefined and the result is 0 (callers check the angle with :func:`angle_between`).
    """
    c = jnp.cross(a, b)
    s2 = jnp.sum(c * c, -1)
    d = jnp.sum(a * b, -1)
    small = s2 < _SMALL
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    d_safe = jnp.where(small, jnp.where(d > 0, d, 1.0), 1.0)
    factor = jnp.where(small, jnp.where(d > 0, 1.0 / d_safe, 0.0), jnp.arctan2(s, d) / s)
    return factor[..., None] * c


def angle_between(a, b):
    """Angle ``(...)`` in [0, pi] between the unit vectors ``a`` and ``b`` ``(..., 3)``."""
    return jnp.arctan2(jnp.linalg.norm(jnp.cross(a, b), axis=-1), jnp.sum(a * b, -1))
