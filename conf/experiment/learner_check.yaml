# @package _global_
# Does the finding depend on the learner? Three cells (conf/cell/): MC and FI300 at 3 Hz
# nominal, where nothing is in doubt, and MC at 5 Hz substituted, the hardest cell, x 5
# seeds x both learners (the packed SAC, algo=sac; stable-baselines3's, algo=sb3_sac: the
# paper's) = 30 runs at 100k frames, with full evaluations at 50k and 100k (results_at/).
# One seed per job (SB3 trains one seed per process). The packed learner's five seeds of a
# cell can instead train as one pack: its members are the same folders, e.g.
#   python -m runners.train cell=mc_5hz_substituted seeds=[0,1,2,3,4] eval.at_frames=[50000,100000] \
#       hydra.run.dir=outputs/learner_check/monoped/substituted/5hz/mc/seed0
# SB3 runs live in .../<controller>-sb3/seed<s> beside them (conf/algo/sb3_sac.yaml
# run_suffix); the report shows the learners side by side and their difference.
#   python -m runners.train -m experiment=learner_check hydra/launcher=joblib
#   python -m runners.grid experiment=learner_check --summary
#   python -m runners.report outputs/learner_check
defaults:
  - override /task: monoped

frames_per_batch: 1         # docs/experiment.md §7 for both learners: one gradient step right after each env step
eval:
  at_frames: [50000, 100000]

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/learner_check
  sweeper:
    params:
      algo: sac,sb3_sac
      cell: mc_3hz_nominal,fi300_3hz_nominal,mc_5hz_substituted
      seed: 0,1,2,3,4
