# @package _global_
# The biped grid of docs/experiment.md §8: 6 controllers x 3 frequencies x 2 conditions x 5 seeds = 180 runs,
# launched as 36 jobs, each the 5 seeds of one cell packed in one process (muscoord.learners.packed).
#   python -m runners.train -m experiment=biped_grid hydra/launcher=joblib
defaults:
  - override /task: biped

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: mc,mo,fi200,fi300,fi600,fi900
      freq: 10,5,3
      obs: nominal,substituted
      seeds: "[0,1,2,3,4]"   # one value (a list), not a sweep: one job per cell
