# Generalization on the whole LASA handwriting dataset (the paper's Fig. 5 experiment at
# scale): 30 shapes x 7 demos x 100 random new start/goal pairs = 21,000 queries, T = 1000,
# with bounds active on part of every trajectory.
#   mtm sweep configs/lasa_generalization.yaml
name: lasa_generalization
dataset:
  source: lasa
  shapes: all
  demos: all
  resample: null        # T = 1000 (as recorded)
queries:
  kind: random
  count: 100
  seed: 0
  start_offset: 15.0    # mm, around each demo's own start
  goal_offset: 10.0     # mm, around each demo's own goal (the origin)
bounds:
  # A band around the straight line from the new start to the new goal. The unbounded
  # reproduction deviates from that line exactly as the demo deviates from its chord, so a
  # relative width below 1 is active on the part of each trajectory that bulges most, while
  # the band (containing the line, hence start and goal) stays feasible.
  kind: band
  relative_width: 0.7
solver:
  name: exact
chunk_size: 700         # one shape (7 demos x 100 queries) per chunk: 30 chunks, one solver call
                        # each; a shape's trajectory file and figure are written as soon as its
                        # chunk is solved (while the next is solved and the figures drawn).
output:
  dir: results/lasa_generalization
  trajectories: true
  table: auto
figures:
  enabled: true
  overview: true
  per_shape: true
  queries_per_demo: 3
