"""mtm-jax: exact, batched Motion Trajectory Morphing in JAX.

Public API (flat, as in optax / optimistix)::

    import mtm_jax
    res = mtm_jax.morph_batch(demos, starts, goals, lower, upper)   # (B, T, D)
    res.x, res.cost, res.converged
"""

from mtm_jax.avoid import AvoidResult, avoid
from mtm_jax.cost import dissimilarity, second_difference
from mtm_jax.morph import MorphResult, morph, morph_batch
from mtm_jax.obstacles import Spheres
from mtm_jax.replan import replan_batch, retime
from mtm_jax.solvers import LBFGSB, Exact, ScipyLBFGSB

__version__ = "0.1.0"

__all__ = [
    "AvoidResult",
    "Exact",
    "LBFGSB",
    "MorphResult",
    "ScipyLBFGSB",
    "Spheres",
    "__version__",
    "avoid",
    "dissimilarity",
    "morph",
    "morph_batch",
    "replan_batch",
    "retime",
    "second_difference",
]
