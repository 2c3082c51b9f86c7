# @package _global_
# The monoped grid of SPEC §8: 6 controllers x 4 frequencies x 5 conditions x 5 seeds = 600 runs.
#   python -m runners.train -m experiment=monoped_grid hydra/launcher=joblib
defaults:
  - override /task: monoped

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: mc,mo,fi200,fi300,fi600,fi900
      freq: 20,10,5,3
      obs: nominal,delayed,partial,delayed_partial,substituted
      seed: 0,1,2,3,4
