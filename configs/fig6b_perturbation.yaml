# Fig. 6b: the goal moves during execution (Algorithms 3 and 4; the paper moves it at T/2).
#   mtm adapt configs/fig6b_perturbation.yaml [--out DIR]
name: fig6b_perturbation
experiment: perturbation
data:
  shapes: all
  demo: 0
  resample: 1000        # LASA's own sampling
queries:
  count: 10
  seed: 0
  start_offset: 5.0
  goal_offset: 3.0
perturbation:
  at: [0.5]             # fractions of the trajectory where the goal moves; e.g. [0.5, 0.75]
  goal_shift: 10.0      # mm: each new goal uniform in a +-10 mm box around the current one
figures:
  shapes: 6
output:
  dir: results/fig6b_perturbation
