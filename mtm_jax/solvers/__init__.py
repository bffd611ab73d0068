"""Solver backends for the MTM box QP, all behind :class:`~mtm_jax.solvers.base.Solver`.

- :class:`Exact` (``"exact"``): banded primal-dual interior point plus an exact active-set
  finish (float64, O(T) per iteration, iteration count independent of T).
- :class:`LBFGSB` (``"lbfgsb"``): the paper's Algorithm 1 with jaxopt's L-BFGS-B.
- :class:`ScipyLBFGSB` (``"scipy"``): scipy's L-BFGS-B one problem at a time (reference).
"""

from mtm_jax.solvers.base import BoxQP, Solver, SolveOutput, kkt_residual, normal_product
from mtm_jax.solvers.exact import Exact
from mtm_jax.solvers.lbfgsb import LBFGSB
from mtm_jax.solvers.scipy_lbfgsb import ScipyLBFGSB

_BY_NAME = {"exact": Exact, "lbfgsb": LBFGSB, "scipy": ScipyLBFGSB}


def resolve_solver(solver) -> Solver:
    """A solver instance from a name (``"exact"``, ``"lbfgsb"``, ``"scipy"``) or an instance."""
    if isinstance(solver, str):
        try:
            return _BY_NAME[solver]()
        except KeyError:
            raise ValueError(
                f"solver: unknown name {solver!r}; expected one of {sorted(_BY_NAME)} "
                "or a solver instance"
            ) from None
    if not hasattr(solver, "solve") or not hasattr(solver, "jittable"):
        raise TypeError(f"solver: expected a name or a solver instance, got {solver!r}")
    return solver


__all__ = [
    "LBFGSB",
    "BoxQP",
    "Exact",
    "ScipyLBFGSB",
    "SolveOutput",
    "Solver",
    "kkt_residual",
    "normal_product",
    "resolve_solver",
]
