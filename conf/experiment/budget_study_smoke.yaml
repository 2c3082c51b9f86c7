# @package _global_
# The budget study's machinery on a tiny scale: MC and FI300 x (5 Hz nominal, 3 Hz
# substituted) x 2 seeds packed, 400 frames with full evaluations at 200, 300 and 400
# (4 episodes each). A minute or two; not a result.
#   python -m runners.train -m experiment=budget_study_smoke hydra/launcher=joblib
#   python -m runners.report outputs/budget_study_smoke
defaults:
  - override /task: monoped
  - override /logger: none

total_frames: 400
progress: false
algo:
  warmup_frames: 200
  hidden: [32, 32]
  batch_size: 32
eval:
  interval: 200
  episodes: 2
  final_episodes: 4
  at_frames: [200, 300, 400]
checkpoint:
  interval: 200

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/budget_study_smoke
  sweeper:
    params:
      controller: mc,fi300
      cell: 5hz_nominal,3hz_substituted
      seeds: "[0,1]"
