"""LTE baseline against a dense least-squares solution written here from Nierhoff et al."""

import numpy as np
import pytest

import mtm_jax
from mtm_jax.baselines import LTE


def _dense_lte(demo, start, goal, weight):
    """Per dimension: lstsq of [L; w e_0; w e_{T-1}] x = [L d; w start; w goal]."""
    t = demo.shape[0]
    lap = np.eye(t)
    for i in range(t):
        nbrs = [j for j in (i - 1, i + 1) if 0 <= j < t]
        for j in nbrs:
            lap[i, j] = -1.0 / len(nbrs)
    pins = np.zeros((2, t))
    pins[0, 0] = pins[1, -1] = weight
    a = np.vstack([lap, pins])
    out = np.empty_like(demo)
    for k in range(demo.shape[1]):
        rhs = np.concatenate([lap @ demo[:, k], [weight * start[k], weight * goal[k]]])
        out[:, k] = np.linalg.lstsq(a, rhs, rcond=None)[0]
    return out


@pytest.mark.parametrize("weight", [0.3, 5.0, 200.0])
def test_matches_dense_least_squares(weight):
    rng = np.random.default_rng(1)
    t, b, d = 60, 4, 3
    demos = np.cumsum(rng.normal(size=(b, t, d)), axis=1)
    starts = rng.normal(size=(b, d)) * 5
    goals = rng.normal(size=(b, d)) * 5
    x = LTE(weight).edit(demos, starts, goals)
    assert x.shape == (b, t, d)
    for i in range(b):
        ref = _dense_lte(demos[i], starts[i], goals[i], weight)
        np.testing.assert_allclose(x[i], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_shared_demo_and_soft_endpoints():
    t = np.linspace(0, 1, 80)
    demo = np.stack([t, np.sin(6 * t)], axis=1)
    starts = np.array([[0.5, -1.0], [0.0, 0.0]])
    goals = np.array([[2.0, 1.0], demo[-1]])
    x_soft = LTE(0.05).edit(demo, starts, goals)
    x_hard = LTE(1e3).edit(demo, starts, goals)
    # unchanged endpoints: the demo itself
    np.testing.assert_allclose(x_soft[1], demo, atol=1e-12)
    # soft: endpoints missed, less so with a larger weight
    e_soft = np.abs(x_soft[0, [0, -1]] - [starts[0], goals[0]]).max()
    e_hard = np.abs(x_hard[0, [0, -1]] - [starts[0], goals[0]]).max()
    assert e_soft > 1e-3 and e_hard < 1e-4 * e_soft
    # not MTM: the end rows keep the demo's end velocities, so J > 0 where MTM's is 0
    mtm = mtm_jax.morph_batch(demo, starts, goals)
    j_lte = np.asarray(mtm_jax.dissimilarity(demo, x_hard[:1])).sum()
    assert np.asarray(mtm.cost)[0].sum() < 1e-12 < j_lte


def test_errors_name_the_argument():
    demo = np.zeros((10, 2))
    with pytest.raises(ValueError, match="weight"):
        LTE(0.0)
    with pytest.raises(ValueError, match="goals"):
        LTE().edit(demo, np.zeros((1, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="demos"):
        LTE().edit(np.zeros((3, 10, 2)), np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="demos"):
        LTE().edit(np.full((10, 2), np.nan), np.zeros((1, 2)), np.zeros((1, 2)))
