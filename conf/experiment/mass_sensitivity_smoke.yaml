# @package _global_
# mass_sensitivity at a tiny budget and one seed (12 runs of 300 control steps, each a
# pack of seed 0 alone, as the study's jobs are packs) to try the study's machinery and
# its report page here. Not a result.
#   python -m runners.train -m experiment=mass_sensitivity_smoke hydra/launcher=joblib
defaults:
  - mass_sensitivity
  - override /logger: none

total_frames: 300
progress: false
algo:
  warmup_frames: 150
eval:
  interval: 150
  episodes: 2
  final_episodes: 4
checkpoint:
  interval: 150

hydra:
  sweep:
    dir: outputs/mass_sensitivity_smoke
  sweeper:
    params:
      seeds: "[0]"
