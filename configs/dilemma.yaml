# The stability / pattern-preserving dilemma (paper section 4, Fig. 4) on all of LASA:
# MTM vs DMP (tau sweep x alpha_s, both forcing-term scalings) vs LTE.
#   mtm dilemma configs/dilemma.yaml            (or: python -m experiments.dilemma ...)
name: dilemma
data:
  shapes: all           # the 30 LASA shapes (or a list of names)
  demos: 7              # the first k demos of each shape (1..7)
  resample: 100         # samples per demo (LASA records 1000)
queries:
  count: 2              # new start/goal pairs per demo
  seed: 0
  start_offset: 15.0    # mm: new start uniform in a +-15 mm box around the demo's start
  goal_offset: 10.0     # mm: new goal uniform in a +-10 mm box around the demo's goal
dmp:
  n_weights: 20         # Gaussian basis functions per dimension
  alpha_y: 25.0         # beta_y = alpha_y / 4 (critical damping)
  substeps: 4           # RK4 steps per sample
  # "goal": forcing term scaled by (g - y0) (Ijspeert et al. 2013, eq. 2.2);
  # "none": unscaled, as movement_primitives does.
  scaling: [goal, none]
  # tau = factor x the demo's duration; the horizon is always the demo's duration.
  tau_factors: [0.5, 0.75, 1.0, 1.5, 2.0]
  # phase at the end of the demo = exp(-alpha_s); 4.605 = movement_primitives' default (0.01)
  alpha_s: [1.0, 4.605, 10.0]
lte:
  weight: 10.0          # soft start/goal constraint weight relative to the Laplacian rows
plots:
  overlay_shapes: [Angle, Sine, WShape, Leaf_1]
  pareto_metric: frechet
output:
  dir: results/dilemma
