# The paper's Fig. 2: a one-period sine demo from 0 to 0, morphed to the new start 0.8 and
# goal -0.3 with the bounds (-2, 2) on the first half and (-0.7, 0.7) on the second half.
# The paper does not give T or the amplitude; we take 100 samples and amplitude 1.
#   mtm sweep configs/fig2_sine.yaml
name: fig2_sine
dataset:
  source: sine
  samples: 100
  periods: 1.0
  amplitude: 1.0
queries:
  kind: explicit
  starts: [[0.8]]
  goals: [[-0.3]]
bounds:
  kind: segments
  segments:
    - {from: 0.0, to: 0.5, lower: -2.0, upper: 2.0}
    - {from: 0.5, to: 1.0, lower: -0.7, upper: 0.7}
solver:
  name: exact
chunk_size: 1
output:
  dir: results/fig2_sine
figures:
  overview: false
  per_shape: true
  queries_per_demo: 1
