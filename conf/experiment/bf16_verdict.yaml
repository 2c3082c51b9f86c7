# @package _global_
# Does bf16 learn as fp32 does? The bf16 learning verdict behind algo.precision=auto
# (muscoord.hardware.BF16_VERDICT; docs/training.md, Precision): MC at 5 Hz substituted, the
# study's headline cell, 10 seeds per precision in packs of 5, paired (the same seeds in fp32
# and in bf16), 100k frames, full evaluations at 50k and 100k (results_at/): 4 jobs, 20 runs.
# Only meaningful on a CPU with native bf16 (avx512_bf16 or amx_bf16) or CUDA: elsewhere bf16
# is emulated and ~10x slower. Each precision has its own folder tree (hydra.sweep.subdir).
#   python -m runners.bf16_verdict train $HOME/muscoord-runs/bf16_verdict     (nice 19, 2 packs at a time)
#   python -m runners.grid experiment=bf16_verdict --summary
#   python -m runners.report outputs/bf16_verdict/fp32     (and .../bf16)
defaults:
  - override /task: monoped

frames_per_batch: 1         # docs/experiment.md §7: one gradient step right after each env step
eval:
  at_frames: [50000, 100000]

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/bf16_verdict
    subdir: ${algo.precision}/${task.name}/${obs.name}/${freq}hz/${controller.tag}/seed${seed}
  sweeper:
    params:
      cell: mc_5hz_substituted
      algo.precision: fp32,bf16
      seeds: "[0,1,2,3,4],[5,6,7,8,9]"
