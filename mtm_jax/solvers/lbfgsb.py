"""The paper's solver: Algorithm 1 with L-BFGS-B (jaxopt), for comparison.

This is the only module that uses jaxopt (unmaintained; pinned to 0.8.5), and it imports it
only when a solve is traced, so that ``import mtm_jax`` does not. Its import-time
deprecation warning is silenced here and nowhere else.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import jax
import jax.numpy as jnp
from jax import lax

from mtm_jax._problem import D2_COLUMNS, BoxQP
from mtm_jax.solvers.base import SolveOutput, Solver, check_fields


@functools.cache
def _jaxopt():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import jaxopt
    return jaxopt


def _cost(u_int, u0, u1):
    u = jnp.concatenate([u0[None], u_int, u1[None]])
    w = D2_COLUMNS.mv(u)
    return jnp.sum(w * w)


@dataclass(frozen=True)
class LBFGSB(Solver):
    """Algorithm 1 of the paper: L-BFGS-B from the straight line, repeated until
    ``|J - J_old| < eps`` (lines 6-11; the paper's "until delta >= eps" is read as the
    intended "until delta < eps").

    Variables are scaled by the problem's length scale, so ``tol`` (jaxopt's projected
    gradient tolerance) and ``eps`` are dimensionless. Its own stopping test is reported as
    ``NOT_CERTIFIED`` / ``MAX_STEPS`` when the library's certificate fails.

    Attributes:
        maxiter: L-BFGS-B iterations per call (line 8).
        tol: jaxopt's stopping tolerance.
        eps: the outer loop's tolerance on the change of J (line 11).
        max_restarts: limit of the outer loop.
        history: L-BFGS memory size.
    """

    maxiter: int = 2000
    tol: float = 1e-9
    eps: float = 1e-14
    max_restarts: int = 5
    history: int = 10

    name = "lbfgsb"

    def __post_init__(self):
        check_fields(self, {"maxiter": 1, "max_restarts": 1, "history": 1}, ("tol", "eps"))

    def solve(self, problem: BoxQP) -> SolveOutput:
        scale = problem.scale[None, :]
        lo = problem.lower / scale
        hi = problem.upper / scale
        u_init = jnp.clip(problem.init / scale, lo, hi)
        solver = _jaxopt().LBFGSB(fun=_cost, maxiter=self.maxiter, tol=self.tol,
                                  history_size=self.history)

        def one(u, lo_i, hi_i):
            bounds = (lo_i[1:-1], hi_i[1:-1])
            u0, u1 = u[0], u[-1]

            def run(v):
                res = solver.run(v, bounds, u0, u1)
                return res.params, res.state

            def cond(c):
                _, j_old, j_new, k, _, _ = c
                return (k < self.max_restarts) & (jnp.abs(j_new - j_old) >= self.eps)

            def body(c):
                v, _, j_new, k, its, _ = c
                v, state = run(v)
                return v, j_new, _cost(v, u0, u1), k + 1, its + state.iter_num, state.error

            v, state = run(u[1:-1])
            c = (v, _cost(u[1:-1], u0, u1), _cost(v, u0, u1), 1, state.iter_num, state.error)
            v, j_old, j_new, _, its, err = lax.while_loop(cond, body, c)
            converged = (err <= self.tol) & (jnp.abs(j_new - j_old) < self.eps)
            return jnp.concatenate([u0[None], v, u1[None]]), converged, its

        u, converged, its = jax.vmap(one, in_axes=(1, 1, 1), out_axes=(1, 0, 0))(
            u_init, lo, hi
        )
        # Unscaling rounds: samples the solver put on a bound are that bound exactly.
        delta = u * scale
        delta = jnp.where(u == lo, problem.lower, jnp.where(u == hi, problem.upper, delta))
        return SolveOutput(delta, converged, its.astype(jnp.int32))
