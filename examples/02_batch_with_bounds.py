"""A batch of queries with per-sample bounds, all solved in one call.

    python examples/02_batch_with_bounds.py [B]

Every query of one LASA demo gets a new start and goal and a band of bounds around the
straight start-goal line (half-width: 70% of the demo's largest deviation from its own
chord, per dimension) that cuts into the unbounded reproduction.
"""

import sys
import time

import numpy as np

import mtm_jax
from mtm_jax.data import load_lasa

B = int(sys.argv[1]) if len(sys.argv) > 1 else 1000

demo = load_lasa("Sshape", resample=500).positions[0]  # (T, 2)
t = demo.shape[0]
rng = np.random.default_rng(0)
starts = demo[0] + rng.uniform(-15, 15, (B, 2))
goals = demo[-1] + rng.uniform(-10, 10, (B, 2))

s = np.linspace(0.0, 1.0, t)[None, :, None]
line = starts[:, None] + s * (goals - starts)[:, None]  # (B, T, 2)
chord = demo[0] + s[0] * (demo[-1] - demo[0])
width = 0.7 * np.abs(demo - chord).max(axis=0)
lower, upper = line - width, line + width

t0 = time.perf_counter()
res = mtm_jax.morph_batch(demo, starts, goals, lower, upper)
seconds = time.perf_counter() - t0
on_bound = ((res.x == lower) | (res.x == upper))[:, 1:-1].any(axis=(1, 2))
print(f"{B} queries, T = {t}: {seconds:.2f} s including compilation")
print(f"certified optimal: {res.success.all(axis=1).mean():.1%} of queries; "
      f"touching a bound: {on_bound.mean():.1%}; max violation {res.max_violation.max():.1e}")
