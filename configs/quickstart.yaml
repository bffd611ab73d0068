# The README's main job: a few LASA shapes, each demo morphed to a few new start/goal pairs,
# with a band of bounds around the straight start-goal line that cuts into every reproduction.
#   mtm sweep configs/quickstart.yaml
name: quickstart
dataset:
  source: lasa
  shapes: [Angle, GShape, Sshape, WShape]
  demos: all            # the 7 demos of each shape
  resample: null        # keep the recorded T = 1000 samples
queries:
  kind: random
  count: 5              # new start/goal pairs per demo
  seed: 0
  start_offset: 15.0    # mm: new start uniform in a +-15 mm box around the demo's start
  goal_offset: 10.0     # mm: new goal uniform in a +-10 mm box around the demo's goal
bounds:
  kind: band            # |x_t - line_t| <= width, line = straight line from new start to new goal
  relative_width: 0.7   # of the demo's largest deviation from its own chord, per dimension
solver:
  name: exact
chunk_size: 140         # all 4 x 7 x 5 queries in one call
output:
  dir: results/quickstart
  trajectories: true
  table: auto           # Parquet if pyarrow is installed, else CSV
figures:
  enabled: true
  overview: true        # one panel per shape
  per_shape: true       # one file per shape
  queries_per_demo: 3   # reproductions drawn per demo
  format: png           # or pdf, svg
  dpi: 110
