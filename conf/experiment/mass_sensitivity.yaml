# @package _global_
# Body-mass sensitivity: {MC, MO, FI300, FI900} x density {1000 (Hopper's 15.8 kg),
# 2000, 4500 (the default, about 71 kg)} kg/m^3 x 3 Hz nominal x 5 seeds = 60 runs, launched as
# 12 jobs, each the 5 seeds of one cell packed in one process (muscoord.learners.packed).
#   python -m runners.train -m experiment=mass_sensitivity hydra/launcher=joblib
#   python -m runners.report outputs/mass_sensitivity        # mass_sensitivity.md / .png
defaults:
  - override /task: monoped
  - override /obs: nominal

freq: 3
run_name: ${task.name}-${obs.name}-${freq}hz-${controller.tag}-d${task.density}-s${seed}
run_group: ${task.name}-${obs.name}-${freq}hz-${controller.tag}-d${task.density}

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/mass_sensitivity
    subdir: ${task.name}/${obs.name}/${freq}hz/${controller.tag}/density${task.density}/seed${seed}
  sweeper:
    params:
      controller: mc,mo,fi300,fi900
      task.density: 1000,2000,4500
      seeds: "[0,1,2,3,4]"   # one value (a list), not a sweep: one job per cell
