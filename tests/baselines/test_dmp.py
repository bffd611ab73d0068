"""DMP baseline: against movement_primitives, the demo itself and the DMP's own theory."""

import math

import numpy as np
import pytest

from mtm_jax.baselines import DMP
from mtm_jax.data import load_lasa


@pytest.fixture(scope="module")
def angle():
    """One LASA demo, 150 samples: positions (T, 2) in mm and the spacing in s."""
    d = load_lasa("Angle", resample=150)
    return d.positions[0], float(d.times[0, 1] - d.times[0, 0])


def _mp_dmp(demo, dt, tau, n_weights, alpha_y=25.0):
    mp = pytest.importorskip("movement_primitives.dmp")
    t = np.arange(demo.shape[0]) * dt
    ref = mp.DMP(demo.shape[1], execution_time=t[-1], dt=dt, n_weights_per_dim=n_weights,
                 alpha_y=alpha_y, beta_y=alpha_y / 4)
    ref.imitate(t, demo)
    ref.execution_time_ = tau  # keeps the weights, rescales phase and dynamics
    return ref


def _mp_rollout(ref, start, goal, run_t):
    """movement_primitives' trajectory, as the exact ODE solution to ~1e-6 relative.

    Its RK4 evaluates the phase one step late (at t + dt, t + 3dt/2, t + 2dt), so we use its
    Euler integrator, first order in the internal step, at two steps and extrapolate
    (Richardson): ``2 y(h / 2) - y(h)``.
    """
    ref.configure(start_y=start, goal_y=goal)
    runs = []
    for int_dt in (1e-4, 5e-5):
        ref.int_dt = int_dt
        runs.append(ref.open_loop(run_t=run_t, step_function="euler-cython")[1])
    return 2.0 * runs[1] - runs[0]


def test_fit_matches_movement_primitives_weights(angle):
    demo, dt = angle
    ref = _mp_dmp(demo, dt, (len(demo) - 1) * dt, n_weights=12)
    ours = DMP(n_weights=12, scaling="none").fit(demo, dt)
    np.testing.assert_allclose(ours.weights, ref.forcing_term.weights_, rtol=1e-6,
                               atol=1e-6 * np.abs(ref.forcing_term.weights_).max())
    np.testing.assert_allclose(ours.centers, ref.forcing_term.centers, rtol=1e-12)
    np.testing.assert_allclose(ours.widths, ref.forcing_term.widths, rtol=1e-10)


@pytest.mark.parametrize("tau_factor", [0.6, 1.0, 1.7])
def test_rollout_matches_movement_primitives(angle, tau_factor):
    """Same demo, parameters and (new) start/goal; tau swept; horizon = demo duration."""
    demo, dt = angle
    dur = (len(demo) - 1) * dt
    ref = _mp_dmp(demo, dt, tau_factor * dur, n_weights=10)
    dmp = DMP(n_weights=10, scaling="none")
    w = dmp.fit(demo, dt)
    start, goal = demo[0] + np.array([5.0, -8.0]), demo[-1] + np.array([-3.0, 4.0])
    y_ref = _mp_rollout(ref, start, goal, dur)
    x = dmp.rollout(w, start[None], goal[None], tau_factor * dur, len(y_ref), dt)[0]
    scale = np.ptp(demo, axis=0).max()
    assert np.abs(x - y_ref).max() < 1e-5 * scale


def test_goal_scaling_matches_movement_primitives_with_rescaled_weights(angle):
    """Ijspeert 2013's s (g - y0) f(s) equals movement_primitives' unscaled forcing term
    with weights multiplied by the query's (g - y0)."""
    demo, dt = angle
    dur = (len(demo) - 1) * dt
    dmp = DMP(n_weights=10, scaling="goal")
    w = dmp.fit(demo, dt)
    start, goal = np.array([-20.0, 15.0]), np.array([4.0, -6.0])
    ref = _mp_dmp(demo, dt, dur, n_weights=10)
    ref.forcing_term.weights_ = np.asarray(w.weights) * (goal - start)[:, None]
    y_ref = _mp_rollout(ref, start, goal, dur)
    x = dmp.rollout(w, start[None], goal[None], dur, len(y_ref), dt)[0]
    assert np.abs(x - y_ref).max() < 1e-5 * np.ptp(demo, axis=0).max()


@pytest.mark.parametrize("scaling", ["goal", "none"])
def test_reproduces_demo_with_its_start_and_goal(angle, scaling):
    demo, dt = angle
    dmp = DMP(n_weights=50, scaling=scaling)
    w = dmp.fit(demo, dt)
    x = dmp.rollout(w, demo[None, 0], demo[None, -1], w.tau, len(demo), dt)[0]
    scale = np.ptp(demo, axis=0).max()
    err = np.abs(x - demo).max()
    assert err < 0.02 * scale, err
    # more basis functions fit better: the error is the function approximator's
    w10 = DMP(n_weights=10, scaling=scaling).fit(demo, dt)
    x10 = dmp.rollout(w10, demo[None, 0], demo[None, -1], w.tau, len(demo), dt)[0]
    assert np.abs(x10 - demo).max() > err


def test_converges_to_goal_when_run_long(angle):
    demo, dt = angle
    dmp = DMP(n_weights=20)
    w = dmp.fit(demo, dt)
    starts = np.array([[-30.0, 10.0], [10.0, 40.0]])
    goals = np.array([[5.0, 5.0], [-10.0, 2.0]])
    x = dmp.rollout(w, starts, goals, w.tau, 6 * len(demo), dt)
    np.testing.assert_allclose(x[:, -1], goals, atol=1e-6)
    assert np.abs(np.diff(x[:, -2:], axis=1)).max() / dt < 1e-5


def test_goal_scaling_is_an_axiswise_stretch_of_the_reproduction(angle):
    """Linear dynamics from rest: y'(t) = g' + (y(t) - g) (g' - y0') / (g - y0)."""
    demo, dt = angle
    dmp = DMP(n_weights=15, scaling="goal")
    w = dmp.fit(demo, dt)
    base = dmp.rollout(w, demo[None, 0], demo[None, -1], w.tau, len(demo), dt)[0]
    start, goal = np.array([[-5.0, 30.0]]), np.array([[3.0, -2.0]])
    x = dmp.rollout(w, start, goal, w.tau, len(demo), dt)[0]
    k = (goal - start) / (demo[-1] - demo[0])
    np.testing.assert_allclose(x, goal + (base - demo[-1]) * k, atol=1e-9 * np.abs(x).max())


def test_tau_is_a_time_scaling(angle):
    """A rollout at c * tau is the rollout at tau sampled at t / c."""
    demo, dt = angle
    dmp = DMP(n_weights=15, substeps=8)
    w = dmp.fit(demo, dt)
    s, g = np.array([[-40.0, 3.0]]), np.array([[2.0, 1.0]])
    slow = dmp.rollout(w, s, g, 2.0 * w.tau, 2 * len(demo) - 1, dt)[0]
    fast = dmp.rollout(w, s, g, w.tau, len(demo), dt)[0]
    np.testing.assert_allclose(slow[::2], fast, atol=1e-6 * np.abs(fast).max())


def test_batched_over_queries_tau_and_stacked_fits(angle):
    demo, dt = angle
    demos = np.stack([demo, demo[::-1].copy()])
    fits = [DMP(n_weights=10, alpha_s=a) for a in (2.0, 8.0)]
    w = [f.fit(d, dt) for f, d in zip(fits, demos)]
    stacked = DMP(n_weights=10).fit(demos, dt)  # two demos at once, default alpha_s
    np.testing.assert_allclose(stacked.weights[1], DMP(n_weights=10).fit(demos[1], dt).weights,
                               rtol=1e-10, atol=1e-9)
    both = type(w[0])(*(np.stack(f) for f in zip(*w)))
    starts = demos[:, 0] + 1.0
    goals = demos[:, -1] - 1.0
    taus = np.array([0.7, 1.3]) * w[0].tau
    out = fits[0].rollout(both, starts, goals, taus, len(demo), dt)
    for i in range(2):
        one = fits[i].rollout(w[i], starts[i:i + 1], goals[i:i + 1], taus[i], len(demo), dt)
        np.testing.assert_allclose(out[i], one[0], rtol=1e-12, atol=1e-12)


def test_errors_name_the_argument(angle):
    demo, dt = angle
    dmp = DMP()
    flat = demo.copy()
    flat[-1, 1] = flat[0, 1]
    with pytest.raises(ValueError, match="dimension 1"):
        dmp.fit(flat, dt)
    DMP(scaling="none").fit(flat, dt)  # fine without goal scaling
    with pytest.raises(ValueError, match="dt"):
        dmp.fit(demo, -0.1)
    with pytest.raises(ValueError, match="n_weights"):
        DMP(n_weights=1)
    with pytest.raises(ValueError, match="scaling"):
        DMP(scaling="relative")
    w = dmp.fit(demo, dt)
    with pytest.raises(ValueError, match="tau"):
        dmp.rollout(w, demo[None, 0], demo[None, -1], [1.0, 2.0], 10, dt)
    with pytest.raises(ValueError, match="goals"):
        dmp.rollout(w, demo[None, 0], demo[None, -1, :1], 1.0, 10, dt)
    with pytest.raises(ValueError, match="weights"):
        dmp.rollout(w, np.zeros((1, 3)), np.ones((1, 3)), 1.0, 10, dt)
    assert math.isclose(dmp.beta, 25.0 / 4)
