"""The O(T) banded kernels against dense numpy linear algebra."""

import jax.numpy as jnp
import numpy as np
from _reference import second_difference_matrix

from mtm_jax._banded import (
    masked_second_difference_lstsq,
    penta_back_solve,
    penta_cholesky,
    penta_solve,
)


def test_penta_cholesky_solve_matches_dense():
    rng = np.random.default_rng(0)
    t, n = 50, 3
    d2 = second_difference_matrix(t)
    mats, rhs = [], rng.normal(size=(t, n))
    m0, m1, m2 = np.zeros((t, n)), np.zeros((t, n)), np.zeros((t, n))
    for j in range(n):
        m = d2.T @ d2 + np.diag(rng.uniform(0.1, 2.0, t))
        mats.append(m)
        m0[:, j] = np.diag(m)
        m1[:-1, j] = np.diag(m, 1)
        m2[:-2, j] = np.diag(m, 2)
    factor, z = penta_cholesky(jnp.asarray(m0), jnp.asarray(m1), jnp.asarray(m2), jnp.asarray(rhs))
    x_fused = np.asarray(penta_back_solve(factor, z))
    x = np.asarray(penta_solve(factor, jnp.asarray(rhs)))
    for j in range(n):
        expected = np.linalg.solve(mats[j], rhs[:, j])
        np.testing.assert_allclose(x[:, j], expected, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(x_fused[:, j], expected, rtol=1e-10, atol=1e-12)


def test_masked_lstsq_matches_dense_lstsq():
    rng = np.random.default_rng(1)
    t, n = 80, 4
    free = rng.uniform(size=(t, n)) > 0.3
    free[0] = free[-1] = False
    rhs = rng.normal(size=(t - 2, n))
    y = np.asarray(masked_second_difference_lstsq(jnp.asarray(free), jnp.asarray(rhs)))
    d2 = second_difference_matrix(t)
    for j in range(n):
        f = free[:, j]
        expected = np.zeros(t)
        expected[f] = np.linalg.lstsq(d2[:, f], rhs[:, j], rcond=None)[0]
        np.testing.assert_allclose(y[:, j], expected, rtol=1e-9, atol=1e-10)
        assert np.all(y[~f, j] == 0.0)


def test_masked_lstsq_accurate_where_normal_equations_are_not():
    """At T = 2000 the normal equations have condition ~T^4 ~ 1e13; QR stays at ~T^2."""
    t = 2000
    s = np.linspace(0, 1, t)
    truth = np.sin(3 * np.pi * s) * s * (1 - s)
    d2 = second_difference_matrix(t)
    free = np.ones((t, 1), bool)
    free[0] = free[-1] = False
    y = np.asarray(masked_second_difference_lstsq(jnp.asarray(free), jnp.asarray(d2 @ truth)[:, None]))
    assert np.max(np.abs(y[:, 0] - truth)) <= 1e-9 * np.ptp(truth)
