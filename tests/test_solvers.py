"""The other backends behind the solver interface, and a peer QP solver as a reference."""

import numpy as np
import pytest
from _reference import bvls, random_problem, second_difference_matrix

import mtm_jax


def small_problem():
    rng = np.random.default_rng(11)
    return random_problem(rng, 3, 24, 2)


@pytest.mark.parametrize(
    "solver", ["lbfgsb", mtm_jax.ScipyLBFGSB(ftol=1e-15, gtol=1e-12)], ids=["jaxopt", "scipy"]
)
def test_lbfgsb_backends_agree_on_small_problem(solver):
    """At T = 24 the problem is well conditioned, so L-BFGS-B converges to the optimum."""
    demos, starts, goals, lower, upper = small_problem()
    res = mtm_jax.morph_batch(demos, starts, goals, lower, upper, solver=solver)
    assert res.x.shape == (3, 24, 2)
    np.testing.assert_array_equal(np.asarray(res.x[:, 0]), starts)
    np.testing.assert_array_equal(np.asarray(res.x[:, -1]), goals)
    assert float(np.max(res.max_violation)) == 0.0
    for b in range(3):
        for d in range(2):
            ref = bvls(demos[b, :, d], starts[b, d], goals[b, d], lower[b, :, d], upper[b, :, d])
            assert np.max(np.abs(np.asarray(res.x[b, :, d]) - ref)) < 1e-4 * np.ptp(demos[b, :, d])
    assert np.all(np.asarray(res.iterations) > 0)


def test_scipy_reports_nonconvergence_honestly():
    demos, starts, goals, lower, upper = small_problem()
    res = mtm_jax.morph_batch(demos, starts, goals, lower, upper,
                              solver=mtm_jax.ScipyLBFGSB(maxiter=1))
    assert not np.all(np.asarray(res.success))


def test_clarabel_agrees_at_t200():
    clarabel = pytest.importorskip("clarabel")
    import scipy.sparse as sp

    rng = np.random.default_rng(12)
    demos, starts, goals, lower, upper = random_problem(rng, 2, 200, 1)
    res = mtm_jax.morph_batch(demos, starts, goals, lower, upper)
    t = 200
    d2 = sp.csc_matrix(second_difference_matrix(t))
    for b in range(2):
        a = d2[:, 1:-1]
        rhs = d2 @ demos[b, :, 0] - d2[:, [0]].toarray()[:, 0] * starts[b, 0] \
            - d2[:, [t - 1]].toarray()[:, 0] * goals[b, 0]
        p = sp.triu(a.T @ a).tocsc()
        q = -(a.T @ rhs)
        lo, hi = lower[b, 1:-1, 0], upper[b, 1:-1, 0]
        rows = [i for i in range(t - 2) if np.isfinite(hi[i])]
        rows_lo = [i for i in range(t - 2) if np.isfinite(lo[i])]
        eye = sp.eye(t - 2, format="csc")
        acon = sp.vstack([eye[rows], -eye[rows_lo]]).tocsc()
        bcon = np.concatenate([hi[rows], -lo[rows_lo]])
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        sol = clarabel.DefaultSolver(p, q, acon, bcon, [clarabel.NonnegativeConeT(len(bcon))],
                                     settings).solve()
        x_ref = np.asarray(sol.x)
        assert str(sol.status) == "Solved"
        # Clarabel's interior point stops at its own gap tolerances, which on this
        # ill-conditioned QP leave ~1e-4 of error in x: compare objectives (ours must not
        # be worse) and positions only to Clarabel's accuracy.
        j_ref = float(np.sum((a @ x_ref - rhs) ** 2))
        j_ours = float(res.cost[b, 0])
        assert j_ours <= j_ref * (1 + 1e-9)
        assert np.max(np.abs(np.asarray(res.x[b, 1:-1, 0]) - x_ref)) < 1e-3 * np.ptp(demos[b])
