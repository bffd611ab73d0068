"""O(T) banded linear algebra for MTM, batched over columns of ``(T, N)`` arrays.

JAX has no banded solver (``jax.lax.linalg.tridiagonal_solve`` is tridiagonal only), so
both kernels here are ``lax.scan`` recurrences over time with every problem of the batch in
the carry:

- :func:`penta_cholesky` / :func:`penta_solve`: Cholesky ``L L^T`` of a symmetric
  positive-definite pentadiagonal matrix (the interior-point Newton systems).
- :func:`masked_second_difference_lstsq`: the exact least-squares solution of
  ``min ||D2 y - r||`` over the free samples with the others pinned, by Givens QR of the
  second-difference matrix itself. Avoiding the normal equations keeps the error at
  ``cond(D2) ~ T^2`` times the rounding unit instead of ``cond(D2^T D2) ~ T^4``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array, lax

# Measured on a 2-core CPU: a light unroll helps the cheap Cholesky recurrences, while
# unrolling the heavier Givens step makes XLA's code slower.
_UNROLL_PENTA = 2
_UNROLL_QR = 1


class PentaFactor(NamedTuple):
    """Banded triangular factor: ``L[i, i] = 1 / inv_d[i]``, ``L[i+1, i] = e[i]``,
    ``L[i+2, i] = f[i]``. Each field is ``(T, N)``; the reciprocal diagonal is stored because
    multiplications are several times cheaper than divisions in the recurrences.
    """

    inv_d: Array
    e: Array
    f: Array


def penta_cholesky(m0: Array, m1: Array, m2: Array, b: Array) -> tuple[PentaFactor, Array]:
    """Cholesky factor of pentadiagonal SPD matrices, fused with the forward solve of ``b``.

    Args:
        m0: ``(T, N)`` diagonal ``M[i, i]``.
        m1: ``(T, N)`` first super-diagonal ``M[i, i+1]`` (last row ignored).
        m2: ``(T, N)`` second super-diagonal ``M[i, i+2]`` (last two rows ignored).
        b: ``(T, N)`` a right-hand side.

    Returns:
        The factor and ``z = L^{-1} b``; finish with :func:`penta_back_solve`.
    """

    def step(carry, m):
        l1, l2, q, z1, z2 = carry  # L[i, i-1], L[i, i-2], L[i+1, i-1], z[i-1], z[i-2]
        a0, a1, a2, bi = m
        inv_d = lax.rsqrt(a0 - l1 * l1 - l2 * l2)
        e = (a1 - q * l1) * inv_d
        f = a2 * inv_d
        z = (bi - l1 * z1 - l2 * z2) * inv_d
        return (e, q, f, z, z1), (inv_d, e, f, z)

    zero = jnp.zeros_like(m0[0])
    _, (d, e, f, z) = lax.scan(step, (zero,) * 5, (m0, m1, m2, b), unroll=_UNROLL_PENTA)
    return PentaFactor(d, e, f), z


def penta_back_solve(factor: PentaFactor, z: Array) -> Array:
    """``x = L^{-T} z``: the second half of a solve with a :func:`penta_cholesky` factor."""
    return _backward(factor, z, _UNROLL_PENTA)


def penta_solve(factor: PentaFactor, b: Array) -> Array:
    """Solve ``L L^T x = b`` for ``(T, N)`` right-hand sides with a :func:`penta_cholesky` factor."""
    return _backward(factor, _forward(factor, b), _UNROLL_PENTA)


def _forward(factor: PentaFactor, b: Array) -> Array:
    d, e, f = factor

    def step(carry, row):
        z1, z2, e1, f1, f2 = carry  # z[i-1], z[i-2], e[i-1], f[i-1], f[i-2]
        di, ei, fi, bi = row
        z = (bi - e1 * z1 - f2 * z2) * di
        return (z, z1, ei, fi, f1), z

    zero = jnp.zeros_like(b[0])
    _, z = lax.scan(step, (zero,) * 5, (d, e, f, b), unroll=_UNROLL_PENTA)
    return z


def _backward(factor: PentaFactor, z: Array, unroll: int) -> Array:
    d, e, f = factor

    def step(carry, row):
        x1, x2 = carry  # x[i+1], x[i+2]
        di, ei, fi, zi = row
        x = (zi - ei * x1 - fi * x2) * di
        return (x, x1), x

    zero = jnp.zeros_like(z[0])
    _, x = lax.scan(step, (zero, zero), (d, e, f, z), reverse=True, unroll=unroll)
    return x


def _givens(x: Array, y: Array) -> tuple[Array, Array, Array]:
    """Rotation ``(c, s)`` with ``c x + s y = r >= 0`` and ``-s x + c y = 0``.

    One ``rsqrt`` instead of ``hypot`` and two divisions (XLA's careful ``hypot`` alone
    costs ~10x here); the entries are O(1) multiples of the problem scale, far from
    overflow or underflow of their squares.
    """
    rr = x * x + y * y
    pos = rr > 0
    inv = lax.rsqrt(jnp.where(pos, rr, 1.0))
    return jnp.where(pos, x * inv, 1.0), y * inv, rr * inv


def masked_second_difference_lstsq(free: Array, rhs: Array) -> Array:
    """Least squares over free samples of the second-difference operator, by Givens QR.

    Solves ``min_y || D2 diag(free) y - rhs ||_2`` with ``y_t = 0`` where ``free_t`` is
    False, for every column at once. ``D2`` is the ``(T-2) x T`` operator
    ``(D2 y)_j = y_{j-1} - 2 y_j + y_{j+1}``. The pinned samples are represented by unit
    rows (``y_t = 0``), so the stacked matrix ``[D2 diag(free); diag(1 - free)]`` has full
    column rank whenever the two endpoints are pinned.

    The QR runs column by column: at column ``k`` the live rows are two leftovers from
    earlier rotations (supported on columns ``k, k+1``), the cost row ``k+1`` (columns
    ``k..k+2``) and the unit row of ``k``; five rotations make the pivot row of ``R`` and
    the two leftovers for column ``k+1``. ``R`` has bandwidth 2, so back substitution is a
    second O(T) scan.

    Args:
        free: ``(T, N)`` bool.
        rhs: ``(T-2, N)`` right-hand side, one entry per second difference.

    Returns:
        ``(T, N)`` the solution, exactly 0 at pinned samples.
    """
    fr = free.astype(rhs.dtype)
    zpad = jnp.zeros((2,) + fr.shape[1:], rhs.dtype)
    # Cost row j = k + 1 enters at column k; it exists for k = 0 .. T-3.
    c0 = jnp.concatenate([fr[:-2], zpad])
    c1 = jnp.concatenate([-2.0 * fr[1:-1], zpad])
    c2 = jnp.concatenate([fr[2:], zpad])
    rc = jnp.concatenate([rhs, zpad])
    sig = 1.0 - fr

    def step(carry, row):
        a0, a1, ra, b1, rb = carry
        k0, k1, k2, kr, s0 = row
        # Column k: rotate the cost row, then the unit row, into leftover a.
        c, s, p0 = _givens(a0, k0)
        p1, p2, rp = c * a1 + s * k1, s * k2, c * ra + s * kr
        k1, k2, kr = -s * a1 + c * k1, c * k2, -s * ra + c * kr
        c, s, q0 = _givens(p0, s0)
        q1, q2, rq = c * p1, c * p2, c * rp  # the unit row has rhs 0
        u1, u2, ru = -s * p1, -s * p2, -s * rp
        # Column k+1: rotate the rest into leftover b.
        c, s, v1 = _givens(b1, k1)
        v2, rv = s * k2, c * rb + s * kr
        k2, kr = c * k2, -s * rb + c * kr
        c, s, w1 = _givens(v1, u1)
        w2, rw = c * v2 + s * u2, c * rv + s * ru
        u2, ru = -s * v2 + c * u2, -s * rv + c * ru
        # Column k+2: the cost row and the unit row leftovers meet; one rotation.
        c, s, z2 = _givens(k2, u2)
        rz = c * kr + s * ru
        return (w1, w2, rw, z2, rz), (1.0 / q0, q1, q2, rq)

    zero = jnp.zeros_like(rhs[0])
    _, (r0, r1, r2, qb) = lax.scan(
        step, (zero,) * 5, (c0, c1, c2, rc, sig), unroll=_UNROLL_QR
    )
    return _backward(PentaFactor(r0, r1, r2), qb, _UNROLL_QR)
