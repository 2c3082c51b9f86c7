# @package _global_
# A tiny grid to try the machinery: 2 controllers x 2 frequencies x 2 seeds = 8 runs of
# 400 control steps each, launched as 4 jobs of 2 seeds packed (muscoord.learners.packed; one update
# per env step, frames_per_batch 1). About a minute in all. Not a result.
#   python -m runners.train -m experiment=smoke_grid hydra/launcher=joblib
defaults:
  - override /task: monoped
  - override /logger: none

total_frames: 400
progress: false
algo:
  warmup_frames: 200
eval:
  interval: 200
  episodes: 2
  final_episodes: 4
checkpoint:
  interval: 200

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/smoke
  sweeper:
    params:
      controller: mc,fi300
      freq: 20,10
      obs: nominal
      seeds: "[0,1]"
