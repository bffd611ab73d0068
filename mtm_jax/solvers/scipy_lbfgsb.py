"""scipy's L-BFGS-B, one problem at a time on the host: a reference for tests and benchmarks.

Not jittable and not fast: it exists so that the figures in ``benchmarks/`` compare against
the solver a reader would reach for first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtm_jax._problem import D2_COLUMNS, BoxQP
from mtm_jax.solvers.base import SolveOutput, Solver, check_fields


def _cost_grad(u_int: np.ndarray, u0: float, u1: float):
    u = np.concatenate(([u0], u_int, [u1]))
    w = D2_COLUMNS.mv(u)
    return float(w @ w), 2.0 * D2_COLUMNS.rmv(w)[1:-1]


@dataclass(frozen=True)
class ScipyLBFGSB(Solver):
    """``scipy.optimize.minimize(method="L-BFGS-B")`` from the straight line (Algorithm 1).

    Attributes:
        maxiter: iteration limit per problem.
        ftol, gtol: scipy's tolerances (on the scaled problem: variables divided by the
            problem's length scale). The defaults are scipy's own.
    """

    maxiter: int = 15000
    ftol: float = 2.220446049250313e-09
    gtol: float = 1e-05

    name = "scipy"
    jittable = False

    def __post_init__(self):
        check_fields(self, {"maxiter": 1}, ("ftol", "gtol"))

    def solve(self, problem: BoxQP) -> SolveOutput:
        from scipy.optimize import minimize

        scale = np.asarray(problem.scale)
        lower, upper = np.asarray(problem.lower), np.asarray(problem.upper)
        lo, hi = lower / scale, upper / scale
        u_init = np.clip(np.asarray(problem.init) / scale, lo, hi)
        out = np.empty_like(u_init)
        converged = np.zeros(u_init.shape[1], bool)
        iterations = np.zeros(u_init.shape[1], np.int32)
        for j in range(u_init.shape[1]):
            u0, u1 = u_init[0, j], u_init[-1, j]
            bounds = list(zip(lo[1:-1, j], hi[1:-1, j]))
            res = minimize(
                _cost_grad, u_init[1:-1, j], args=(u0, u1), jac=True, method="L-BFGS-B",
                bounds=bounds,
                options={"maxiter": self.maxiter, "ftol": self.ftol, "gtol": self.gtol},
            )
            out[:, j] = np.concatenate(([u0], res.x, [u1]))
            converged[j] = bool(res.success)
            iterations[j] = res.nit
        # Unscaling rounds: samples the solver put on a bound are that bound exactly.
        delta = np.where(out == lo, lower, np.where(out == hi, upper, out * scale))
        return SolveOutput(delta, converged, iterations)
