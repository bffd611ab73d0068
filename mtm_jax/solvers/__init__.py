"""Solver backends for the MTM box QP, all behind :class:`~mtm_jax.solvers.base.Solver`.

- :class:`Exact` (``"exact"``): a primal-dual active set on exact spline face solves, with a
  banded interior point as the fallback (float64, parallel in time).
- :class:`LBFGSB` (``"lbfgsb"``): the paper's Algorithm 1 with jaxopt's L-BFGS-B (jaxopt is
  imported when this solver is first used).
- :class:`ScipyLBFGSB` (``"scipy"``): scipy's L-BFGS-B one problem at a time (reference).

Every backend's answer is certified by the same KKT certificate (:mod:`mtm_jax._face`).
"""

from mtm_jax.solvers.base import SolveOutput, Solver
from mtm_jax.solvers.exact import Exact
from mtm_jax.solvers.lbfgsb import LBFGSB
from mtm_jax.solvers.scipy_lbfgsb import ScipyLBFGSB

#: Solver classes by the name that ``morph_batch(solver=...)`` and configs use.
SOLVERS = {cls.name: cls for cls in (Exact, LBFGSB, ScipyLBFGSB)}


_DEFAULTS: dict[str, Solver] = {}


def resolve_solver(solver) -> Solver:
    """A solver instance from a name (``"exact"``, ``"lbfgsb"``, ``"scipy"``: the class with
    its default options, one instance per name) or an instance."""
    if isinstance(solver, str):
        if solver in _DEFAULTS:
            return _DEFAULTS[solver]
        try:
            return _DEFAULTS.setdefault(solver, SOLVERS[solver]())
        except KeyError:
            raise ValueError(
                f"solver: unknown name {solver!r}; expected one of {sorted(SOLVERS)} "
                "or a solver instance"
            ) from None
    if not isinstance(solver, Solver):
        raise TypeError(f"solver: expected a name or a mtm_jax.solvers.Solver instance, got "
                        f"{solver!r}")
    return solver


__all__ = ["LBFGSB", "SOLVERS", "Exact", "ScipyLBFGSB", "SolveOutput", "Solver",
           "resolve_solver"]
