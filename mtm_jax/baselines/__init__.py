"""Baselines that MTM is compared with, in the package's array conventions.

- :class:`DMP`: discrete dynamic movement primitives (Ijspeert et al. 2013), batched over
  queries and time constants in JAX.
- :class:`LTE`: Laplacian trajectory editing (Nierhoff et al. 2016) with soft start and
  goal constraints, one sparse least-squares solve.
"""

from mtm_jax.baselines.dmp import DMP, DMPWeights
from mtm_jax.baselines.lte import LTE

__all__ = ["DMP", "DMPWeights", "LTE"]
