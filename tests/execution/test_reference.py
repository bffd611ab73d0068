"""The joint reference (quintic spline, splices) and the phase (filter, warp) against finite
differences, a numerical ODE solution and the properties they are built to have."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mtm_jax.execution import phase as ph
from mtm_jax.execution import reference as rf


@pytest.fixture(scope="module")
def samples():
    rng = np.random.default_rng(0)
    t = np.arange(60.0)[:, None]
    return np.sin(0.1 * t * np.array([1.0, 0.7, 1.3])) + 0.01 * rng.normal(size=(60, 3))


def _dense(ref, lo, hi, n=20001):
    s = np.linspace(lo, hi, n)
    return s, rf.evaluate(ref, s)


def test_interpolates_the_samples_and_derivatives_match_finite_differences(samples):
    ref = rf.interpolate(samples)
    q, _, _ = rf.evaluate(ref, np.arange(60.0))
    np.testing.assert_allclose(q, samples, atol=1e-13)
    s, (q, dq, ddq) = _dense(ref, 0.0, 59.0)
    h = s[1] - s[0]
    np.testing.assert_allclose(np.gradient(q, h, axis=0)[1:-1], dq[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.gradient(dq, h, axis=0)[1:-1], ddq[1:-1], atol=1e-4)
    # Natural ends: the third derivative vanishes at both ends.
    d3 = np.gradient(ddq, h, axis=0)
    assert np.max(np.abs(d3[[1, -2]])) < 1e-2 * np.max(np.abs(d3))


def test_continuous_to_second_order_at_every_break(samples):
    ref = rf.interpolate(samples)
    eps = 1e-9
    for b in ref.breaks[1:-1]:
        left = rf.evaluate(ref, np.array([b - eps]))
        right = rf.evaluate(ref, np.array([b + eps]))
        for k, tol in enumerate((1e-8, 1e-7, 1e-6)):
            np.testing.assert_allclose(left[k], right[k], atol=tol)


@pytest.mark.parametrize("s_e", [20.0, 20.37, 20.999])
def test_splice_keeps_the_past_and_is_c2_at_the_switch(samples, s_e):
    ref = rf.interpolate(samples)
    k = int(np.floor(s_e))
    new = samples.copy()
    new[k + 2:] += np.linspace(0.0, 0.3, 60 - k - 2)[:, None] * [1.0, -1.0, 0.5]
    spliced = rf.splice(ref, s_e, new, k + 2)
    before = np.linspace(0.0, s_e - 1e-6, 500)
    for a, b in zip(rf.evaluate(ref, before), rf.evaluate(spliced, before)):
        np.testing.assert_allclose(a, b, atol=1e-14)  # the executed past is untouched
    eps = 1e-9
    left = rf.evaluate(ref, np.array([s_e - eps]))
    right = rf.evaluate(spliced, np.array([s_e + eps]))
    for k_, tol in enumerate((1e-8, 1e-7, 1e-6)):
        np.testing.assert_allclose(left[k_], right[k_], atol=tol)
    q, _, _ = rf.evaluate(spliced, np.arange(k + 2, 60.0))
    np.testing.assert_allclose(q, new[k + 2:], atol=1e-12)


def test_splice_rejects_a_switch_too_far_from_the_first_new_sample(samples):
    ref = rf.interpolate(samples)
    with pytest.raises(ValueError, match="first - 2 <= s_e < first"):
        rf.splice(ref, 10.5, samples, 15)


def test_batch_evaluation_equals_row_by_row(samples):
    a = rf.interpolate(samples)
    b = rf.splice(a, 30.2, samples[::-1].copy(), 32)
    breaks, coef, segments = rf.stack([a, b], 70)
    s = np.array([np.linspace(0, 59, 37), np.linspace(59, 0, 37)])
    batch = rf.evaluate_batch(breaks, coef, segments, s)
    for row, ref in enumerate((a, b)):
        for got, want in zip(batch, rf.evaluate(ref, s[row])):
            np.testing.assert_allclose(got[row], want, atol=1e-14)


def test_phase_filter_closed_form_equals_the_ode():
    omega = 20.0
    state = ph.PhaseState(np.array([3.0]), np.array([40.0]), np.array([-100.0]))
    target = np.array([5.0])
    tau = np.linspace(0.0, 0.5, 51)
    s, rate, accel = ph.advance(state, target, omega, tau)

    def rhs(_, y):
        return [y[1], y[2], omega ** 2 * (target[0] - y[1]) - 2 * omega * y[2]]

    ode = solve_ivp(rhs, (0.0, 0.5), [3.0, 40.0, -100.0], t_eval=tau, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(s[0], ode.y[0], atol=1e-8)
    np.testing.assert_allclose(rate[0], ode.y[1], atol=1e-7)
    np.testing.assert_allclose(accel[0], ode.y[2], atol=1e-6)


def test_warp_rests_at_both_ends_and_is_c2():
    last, delta = 99.0, 4.0
    s = np.linspace(0.0, last + 2 * delta, 200001)
    sig, dsig, ddsig = ph.warp(s, last, delta)
    assert sig[0] == 0.0 and sig[-1] == last
    assert dsig[0] == dsig[-1] == 0.0 and ddsig[0] == ddsig[-1] == 0.0
    np.testing.assert_allclose(sig[(s > 2 * delta) & (s < last)] - s[(s > 2 * delta) & (s < last)],
                               -delta)
    h = s[1] - s[0]
    np.testing.assert_allclose(np.gradient(sig, h)[1:-1], dsig[1:-1], atol=1e-6)
    np.testing.assert_allclose(np.gradient(dsig, h)[1:-1], ddsig[1:-1], atol=1e-5)
    assert np.all(np.diff(sig) >= 0)
    assert np.max(np.abs(np.diff(ddsig))) < 1e-4  # no jump in the second derivative
    for target in (0.0, 1.3, 4.0, 50.0, 97.2, 99.0):
        assert ph.warp(ph.unwarp(target, last, delta), last, delta)[0] == pytest.approx(
            target, abs=1e-9)


def test_stop_factor():
    g = ph.stop_factor(np.array([0.0, 1e-3, 2e-3, 11e-3]), free=1e-3, scale=1e-3)
    np.testing.assert_allclose(g, [1.0, 1.0, 0.5, 1.0 / 101.0])


def test_nearest_samples_against_a_dense_search():
    """The arm's own phase: per row, the nearest point of the polyline on the segments from
    floor(sigma) - window to sigma, found by sampling each segment densely."""
    rng = np.random.default_rng(4)
    paths = np.cumsum(rng.normal(0.0, 0.01, (6, 40, 3)), axis=1)
    sigma = np.array([0.0, 0.4, 7.3, 20.0, 38.9, 39.0])
    points = paths[np.arange(6), np.floor(sigma).astype(int)] + rng.normal(0, 0.01, (6, 3))
    got = ph.nearest_samples(paths, points, sigma, window=5)
    u = np.linspace(0.0, 1.0, 20001)
    for r in range(6):
        hi = min(int(np.floor(sigma[r])), 38)
        best = (np.inf, None)
        for k in range(max(hi - 5, 0), hi + 1):
            pts = paths[r, k] + u[:, None] * (paths[r, k + 1] - paths[r, k])
            d = np.linalg.norm(pts - points[r], axis=1)
            if d.min() < best[0]:
                best = (d.min(), k + u[np.argmin(d)])
        assert got[r] == pytest.approx(min(best[1], sigma[r]), abs=1e-4)


def test_paper_ratio_by_hand_and_its_undefined_case():
    """Lines 11 and 17 by hand (chords ``max_j |E_k - E_T|``); an old remainder already at
    its end with a new one that moves has no ratio (1, said in the note); any other bad
    input is an error, not a kept time step."""
    from mtm_jax.execution._planning import PaperRetiming

    paper_ratio = PaperRetiming().ratio

    before = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 1.0], [3.0, 1.0]])
    after = before.copy()
    after[2:] = [[2.5, 1.0], [4.0, 2.0]]
    ratio, note = paper_ratio(0.01, before, after, 1)
    assert ratio == pytest.approx(max(3.0, 1.5) / max(2.0, 0.5)) and note == ""
    still = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
    moved = still.copy()
    moved[2:] = [[1.2, 1.0], [1.5, 0.8]]
    ratio, note = paper_ratio(0.01, still, moved, 1)
    assert ratio == 1.0 and "paper ratio undefined" in note and "dist_old = 0" in note
    with pytest.raises(ValueError, match="dt"):
        paper_ratio(-0.01, before, after, 1)
    with pytest.raises(ValueError, match="t_switch"):
        paper_ratio(0.01, before, after, 3)
