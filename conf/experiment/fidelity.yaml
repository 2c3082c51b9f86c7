# @package _global_
# The study's headline row at the budget where it settles: MC, MO and FI300 at 5 Hz with
# substituted observations (docs/experiment.md §8), 5 seeds packed per job, 1M frames, with a
# full evaluation (100 fresh terrains, deterministic and stochastic policy) every 100k frames
# into results_at/ (eval.at_frames): 3 jobs, 15 runs. The paper's row: success 95.8 / 23.0 /
# 0.0 %, normalized return 0.832 / 0.429 / 0.081 (docs/fidelity.md). A run finished at a
# smaller budget (total_frames=300000) extends to 1M instead of starting again.
#   python -m runners.train -m experiment=fidelity hydra/launcher=joblib
#   python -m runners.grid experiment=fidelity --summary
#   python -m runners.report outputs/fidelity
# The run behind docs/fidelity.md, its cost and its resume command: docs/fidelity.md.
defaults:
  - override /task: monoped

frames_per_batch: 1         # one gradient step right after each env step (§7)
total_frames: 1000000
eval:
  at_frames: [100000, 200000, 300000, 400000, 500000, 600000, 700000, 800000, 900000, 1000000]

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/fidelity
  sweeper:
    params:
      controller: mc,mo,fi300
      cell: 5hz_substituted
      seeds: "[0,1,2,3,4]"
