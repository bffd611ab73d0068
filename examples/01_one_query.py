"""One query: morph a LASA demo to a new start and goal (the paper's Algorithm 1).

    python examples/01_one_query.py [T]

Without bounds the optimum is the demo plus a linear ramp between the endpoint offsets
(J = 0); the result is certified either way.
"""

import sys

import numpy as np

import mtm_jax
from mtm_jax.data import load_lasa

T = int(sys.argv[1]) if len(sys.argv) > 1 else 1000

demo = load_lasa("Angle", resample=T).positions[0]  # (T, 2) in mm
start = demo[0] + np.array([5.0, -3.0])
goal = demo[-1] + np.array([-2.0, 4.0])

res = mtm_jax.morph(demo, start, goal)
print(f"T = {T}: x {res.x.shape}, starts at {res.x[0]}, ends at {res.x[-1]}")
print(f"pattern cost J per dimension {res.cost}, certified {res.success}")

# The same query with a ceiling: no sample above y = 30 mm.
upper = np.array([np.inf, 30.0])
capped = mtm_jax.morph(demo, start, goal, upper=upper)
print(f"with y <= 30 mm: max y {capped.x[:, 1].max():.3f} mm, J {capped.cost}, "
      f"certified {capped.success}")
