"""Spline face solves and the certificate (mtm_jax._face) against dense linear algebra."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _reference import exact_certificate, second_difference_matrix

from mtm_jax._face import certify, multipliers, solve_face
from mtm_jax._problem import BoxQP

# Jitted once per shape: called eagerly, every operation of the solve compiles on its own
# (4-5x the compile time).
solve_face = jax.jit(solve_face, static_argnames=("max_knots", "differentiable"))
multipliers = jax.jit(multipliers)
certify = jax.jit(certify, static_argnames=("max_knots",))


def random_faces(rng, t, n):
    """Random bounds (some samples fixed) and random pins, runs of pins included."""
    lo = rng.normal(size=(t, n))
    hi = lo + np.where(rng.random((t, n)) < 0.15, 0.0, np.abs(rng.normal(size=(t, n))))
    lo[0] = hi[0] = lo[-1] = hi[-1] = 0.0
    fixed = lo == hi
    density = rng.uniform(0.0, 0.7, n)
    pinned = (rng.random((t, n)) < density) & ~fixed
    pinned[:, 0] = False  # one column with a single pin (3 knots)
    fixed[1:-1, 0] = False
    lo[1:-1, 0], hi[1:-1, 0] = -1.0, 1.0
    pinned[t // 2, 0] = True
    side = rng.random((t, n)) < 0.5
    return lo, hi, fixed, pinned & side, pinned & ~side


def dense_face(lo, hi, fixed, at_lower, at_upper):
    t = lo.shape[0]
    d2 = second_difference_matrix(t)
    pinned = fixed | at_lower | at_upper
    v = np.where(at_upper, hi, np.where(pinned, lo, 0.0))
    free = ~pinned
    y = np.linalg.lstsq(d2[:, free], -d2[:, pinned] @ v[pinned], rcond=None)[0]
    delta = v.copy()
    delta[free] = y
    grad = d2.T @ (d2 @ delta)
    inner = np.zeros(t, bool)
    inner[1:-1] = True
    return delta, np.where(pinned & inner, grad, 0.0)


@pytest.mark.parametrize("t", [3, 4, 7, 30, 120])
@pytest.mark.parametrize("max_knots", [32, 6])
def test_face_optimum_and_multipliers_match_dense(t, max_knots):
    rng = np.random.default_rng(t)
    lo, hi, fixed, al, au = random_faces(rng, t, 40)
    face = solve_face(*(jnp.asarray(a) for a in (lo, hi, fixed, al, au)), max_knots=max_knots)
    pinned = fixed | al | au
    free = ~pinned
    knots = pinned & (np.roll(free, 1, axis=0) | np.roll(free, -1, axis=0))
    knots[0] = knots[-1] = True
    # Faces with more knots than the solve handles are flagged, never passed off as solved.
    np.testing.assert_array_equal(np.asarray(face.exact), knots.sum(axis=0) <= max_knots)
    full_mult = multipliers(face, jnp.asarray(pinned))
    for j in np.flatnonzero(np.asarray(face.exact)):
        ref, mult = dense_face(lo[:, j], hi[:, j], fixed[:, j], al[:, j], au[:, j])
        scale = max(np.abs(ref).max(), 1.0)
        np.testing.assert_allclose(np.asarray(face.delta[:, j]), ref, atol=1e-11 * scale)
        np.testing.assert_allclose(np.asarray(full_mult[:, j]), mult, atol=1e-10 * scale)
    assert np.asarray(face.exact).sum() >= (10 if max_knots > 6 or t < 30 else 1)  # not vacuous


def test_differentiable_form_is_the_same_solve():
    rng = np.random.default_rng(5)
    args = [jnp.asarray(a) for a in random_faces(rng, 50, 30)]
    a = solve_face(*args)
    b = solve_face(*args, differentiable=True)
    np.testing.assert_array_equal(np.asarray(a.delta), np.asarray(b.delta))


def test_spline_face_exact_at_large_t():
    """Two pins at T = 4000 (normal equations: condition ~1e14) against the exact rational
    face optimum of the test reference."""
    t = 4000
    lo = np.full((t, 1), -np.inf)
    hi = np.full((t, 1), np.inf)
    lo[0] = hi[0] = lo[-1] = hi[-1] = 0.0
    at = np.zeros((t, 1), bool)
    lo[1400], lo[2600] = 1.0, 0.5
    at[1400] = at[2600] = True
    face = solve_face(jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(lo == hi), jnp.asarray(at),
                      jnp.zeros((t, 1), bool))
    d = np.asarray(face.delta[:, 0])
    dist, stationary = exact_certificate(np.zeros(t), 0.0, 0.0, lo[:, 0], hi[:, 0], d, kkt=False)
    assert stationary and dist <= 1e-14
    assert d[1400] == 1.0 and d[2600] == 0.5


def test_certificate_accepts_the_optimum_and_rejects_near_misses():
    rng = np.random.default_rng(7)
    t = 80
    lo = np.full((t, 1), -np.inf)
    hi = np.full((t, 1), np.inf)
    lo[0] = hi[0] = lo[-1] = hi[-1] = 0.0
    lo[30:50] = 1.0 + 0.01 * rng.normal(size=(20, 1))
    problem = BoxQP(jnp.asarray(lo), jnp.asarray(hi), jnp.zeros((t, 1)), jnp.ones(1))
    at = np.zeros((t, 1), bool)
    at[[30, 49]] = True
    # Build the optimum by a plain active-set loop on the dense face solve.
    for _ in range(50):
        delta, mult = dense_face(lo[:, 0], hi[:, 0], lo[:, 0] == hi[:, 0], at[:, 0],
                                 np.zeros(t, bool))
        bad = at[:, 0] & (mult < -1e-13)
        viol = np.where(~at[:, 0] & np.isfinite(lo[:, 0]), lo[:, 0] - delta, -np.inf)
        if not bad.any() and viol.max() <= 1e-13:
            break
        at[bad, 0] = False
        if viol.max() > 1e-13:
            at[np.argmax(viol), 0] = True
    delta[at[:, 0]] = lo[at[:, 0], 0]
    opt = jnp.asarray(delta[:, None])
    assert bool(certify(problem, opt)[0])
    free = int(np.flatnonzero(~at[1:-1, 0])[10]) + 1
    for bump in (1e-6, -1e-6):
        near = opt.at[free, 0].add(bump)
        assert not bool(certify(problem, near)[0])
    # Dropping a needed pin: the face optimum violates the bound there.
    pins = np.flatnonzero(at[:, 0])
    wrong = np.asarray(opt).copy()
    wrong[pins[0]] += 1e-3
    assert not bool(certify(problem, jnp.asarray(wrong))[0])
