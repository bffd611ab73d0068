# Fig. 6a: LASA shapes with circle obstacles placed on the reproduction (Algorithm 2).
#   mtm adapt configs/fig6a_obstacles.yaml [--out DIR]   (or: python -m experiments.adaptation ...)
name: fig6a_obstacles
experiment: obstacles
data:
  shapes: all           # the 30 LASA shapes (or a list of names)
  demo: 0               # which of the 7 demos of each shape (0-6)
  resample: 200         # samples per demo (LASA records 1000)
queries:
  count: 10             # new start/goal pairs per shape
  seed: 0
  start_offset: 5.0     # mm: new start uniform in a +-5 mm box around the demo's start
  goal_offset: 3.0      # mm: new goal uniform in a +-3 mm box around the demo's goal
obstacles:
  count: [1, 3]         # circles per query, uniform in [low, high]
  radius: [2.0, 5.0]    # mm, uniform (LASA shapes span ~40 mm)
  place: [0.2, 0.8]     # centres near samples in this part of the path (fractions of T)
  offset: 0.4           # centre within offset * radius of that sample
avoid:                  # mtm_jax.avoid's defaults: nothing here needs tuning
  window: null          # null: w = the crossing's length; or w in samples (paper's line 26)
  margin: 0.0           # mm of clearance added to every radius
  max_iterations: 10
figures:
  shapes: 6             # panels (the first query of the first 6 shapes); 0: no figure
output:
  dir: results/fig6a_obstacles
