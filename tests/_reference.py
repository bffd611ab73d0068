"""Independent dense references for the MTM problem, written for the tests only."""

from __future__ import annotations

import numpy as np
from scipy.optimize import lsq_linear


def second_difference_matrix(t: int) -> np.ndarray:
    d2 = np.zeros((t - 2, t))
    for j in range(t - 2):
        d2[j, j : j + 3] = (1.0, -2.0, 1.0)
    return d2


def bvls(demo: np.ndarray, start: float, goal: float, lower: np.ndarray, upper: np.ndarray):
    """One dimension of MTM by scipy's bounded-variable least squares (dense, exact active set)."""
    t = demo.shape[0]
    d2 = second_difference_matrix(t)
    a = d2[:, 1:-1]
    b = d2 @ demo - d2[:, 0] * start - d2[:, -1] * goal
    res = lsq_linear(a, b, bounds=(lower[1:-1], upper[1:-1]), method="bvls", tol=1e-15,
                     lsq_solver="exact")
    return np.concatenate([[start], res.x, [goal]])


def kkt_certificate(demo, x, lower, upper):
    """Certify that x is the optimum of one MTM dimension, with dense linear algebra.

    Pinned samples are those where x sits exactly on a bound (and the endpoints). On that
    face the optimum is an equality-constrained least squares problem, solved here by dense
    QR (numpy lstsq). x is optimal iff it equals that face optimum, the free samples lie
    within their bounds and the multipliers of the pinned samples have the right sign.

    Returns:
        (max |x - face optimum|, min sign-corrected multiplier / scale, max bound violation).
    """
    t = demo.shape[0]
    d2 = second_difference_matrix(t)
    at_lo = x == lower
    at_hi = x == upper
    pinned = at_lo | at_hi
    pinned[0] = pinned[-1] = True
    free = ~pinned
    rhs = d2 @ demo - d2[:, pinned] @ x[pinned]
    y, *_ = np.linalg.lstsq(d2[:, free], rhs, rcond=None)
    face = x.copy()
    face[free] = y
    grad = d2.T @ (d2 @ face - d2 @ demo)  # gradient of J / 2
    inner = np.zeros(t, bool)
    inner[1:-1] = True
    ineq = inner & (lower != upper)  # an equality's multiplier may have either sign
    mult = np.concatenate([grad[at_lo & ineq], -grad[at_hi & ineq]])
    scale = max(np.ptp(demo), 1e-300)
    min_mult = mult.min() / scale if mult.size else 0.0
    viol = max(np.max(lower - x), np.max(x - upper), 0.0)
    return np.max(np.abs(face - x)), min_mult, viol


def random_problem(rng: np.random.Generator, b: int, t: int, d: int):
    """Random smooth demos, starts, goals, and bounds that cut into the unbounded optimum
    on part of each trajectory while keeping the start and goal feasible."""
    s = np.linspace(0.0, 1.0, t)
    freq = rng.uniform(0.5, 3.0, (b, 1, d))
    phase = rng.uniform(0, 2 * np.pi, (b, 1, d))
    demos = np.sin(2 * np.pi * freq * s[None, :, None] + phase) + 0.3 * s[None, :, None]
    starts = demos[:, 0] + rng.uniform(-0.5, 0.5, (b, d))
    goals = demos[:, -1] + rng.uniform(-0.5, 0.5, (b, d))
    ramp = (starts - demos[:, 0])[:, None] + s[None, :, None] * (
        (goals - demos[:, -1]) - (starts - demos[:, 0])
    )[:, None]
    free_opt = demos + ramp
    hi_cut = np.quantile(free_opt, 0.8, axis=1)
    lo_cut = np.quantile(free_opt, 0.2, axis=1)
    hi_cut = np.maximum(hi_cut, np.maximum(starts, goals))
    lo_cut = np.minimum(lo_cut, np.minimum(starts, goals))
    seg = (s > 0.25) & (s < 0.8)
    upper = np.where(seg[None, :, None], hi_cut[:, None, :], np.inf)
    lower = np.where(seg[None, :, None], lo_cut[:, None, :], -np.inf)
    return demos, starts, goals, lower, upper
