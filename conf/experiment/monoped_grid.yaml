# @package _global_
# The monoped grid of docs/experiment.md §8: 6 controllers x 4 frequencies x 5 conditions x 5 seeds = 600 runs,
# launched as 120 jobs: each trains the 5 seeds of one cell as a pack in one process
# (muscoord.learners.packed), every seed in its own folder .../<controller>/seed<s>.
#   python -m runners.train -m experiment=monoped_grid hydra/launcher=joblib
#   ... seeds=null seed=0,1,2,3,4     # the same 600 runs as 600 solo jobs (one seed per process)
defaults:
  - override /task: monoped

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: mc,mo,fi200,fi300,fi600,fi900
      freq: 20,10,5,3
      obs: nominal,delayed,partial,delayed_partial,substituted
      seeds: "[0,1,2,3,4]"   # one value (a list), not a sweep: one job per cell
