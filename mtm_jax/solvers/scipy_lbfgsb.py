"""scipy's L-BFGS-B, one problem at a time on the host: a reference for tests and benchmarks.

Not jittable and not fast: it exists so that the figures in ``benchmarks/`` compare against
the solver a reader would reach for first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtm_jax.solvers.base import BoxQP, SolveOutput


def _cost_grad(u_int: np.ndarray, u0: float, u1: float):
    u = np.concatenate(([u0], u_int, [u1]))
    w = u[:-2] - 2.0 * u[1:-1] + u[2:]
    wp = np.concatenate(([0.0], w, [0.0]))
    g = 2.0 * (wp[:-2] - 2.0 * wp[1:-1] + wp[2:])
    return float(w @ w), g


@dataclass(frozen=True)
class ScipyLBFGSB:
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

    def solve(self, problem: BoxQP) -> SolveOutput:
        from scipy.optimize import minimize

        scale = np.asarray(problem.scale)
        lo = np.asarray(problem.lower) / scale
        hi = np.asarray(problem.upper) / scale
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
        return SolveOutput(out * scale, converged, iterations)
