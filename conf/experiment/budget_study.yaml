# @package _global_
# Where do results settle? MC, MO and FI300 over the monoped's five conditions at 5 Hz and
# substituted at 3 Hz (conf/cell/), 5 seeds packed per job, 300k frames each, with a full
# evaluation (100 fresh terrains, deterministic and stochastic) at 25k, 50k, 100k, 200k and
# 300k frames into results_at/ (eval.at_frames): 3 x 6 = 18 jobs, 90 runs. The report's
# budgets_at page reads them: curves with seed-bootstrap CIs and whether each cell settled.
# A finished 100k run of the same config extends to 300k instead of starting again.
#   python -m runners.train -m experiment=budget_study hydra/launcher=joblib
#   python -m runners.grid experiment=budget_study --summary
#   python -m runners.report outputs/budget_study
# Cost: docs/experiments.md (Budget study).
defaults:
  - override /task: monoped

total_frames: 300000
eval:
  at_frames: [25000, 50000, 100000, 200000, 300000]

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/budget_study
  sweeper:
    params:
      controller: mc,mo,fi300
      cell: 5hz_nominal,5hz_delayed,5hz_partial,5hz_delayed_partial,5hz_substituted,3hz_substituted
      seeds: "[0,1,2,3,4]"
