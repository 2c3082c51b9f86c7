# @package _global_
# Does the finding depend on the learner? MC and FI300 x 3 Hz x nominal x 5 seeds x both
# learners (TorchRL's SAC, algo=sac; stable-baselines3's, algo=sb3_sac: the paper's) = 20 runs,
# one seed per job (SB3 trains one seed per process; no seeds=[...] packs here), at the
# study's budget. SB3 runs live in .../<controller>-sb3/seed<s> beside the TorchRL ones
# (conf/algo/sb3_sac.yaml run_suffix); the report shows the learners side by side.
#   python -m runners.train -m experiment=learner_check hydra/launcher=joblib
#   python -m runners.grid experiment=learner_check --summary
#   python -m runners.report outputs/learner_check
defaults:
  - override /task: monoped

frames_per_batch: 1         # SPEC §7 for both learners: one gradient step right after each env step

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/learner_check
  sweeper:
    params:
      algo: sac,sb3_sac
      controller: mc,fi300
      freq: 3
      obs: nominal
      seed: 0,1,2,3,4
