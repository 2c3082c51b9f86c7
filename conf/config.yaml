# python -m runners.train [group=option ...] [key=value ...]
# Groups: task (monoped, biped), controller (mc, mo, fi200..fi900, fi), obs (nominal,
# delayed, partial, delayed_partial, substituted), algo (sac, sb3_sac), logger (wandb, csv, tensorboard, none),
# cell (one grid cell: 3hz_nominal, ..., 5hz_substituted set freq and obs; mc_3hz_nominal, mc_5hz_substituted
# and fi300_3hz_nominal also the controller), experiment (below), hydra/launcher (basic, joblib, submitit_slurm,
# submitit_local), hydra/sweeper (checked). The experiment itself: docs/experiment.md.
defaults:
  - task: monoped
  - controller: mc
  - obs: nominal
  - algo: sac
  - logger: wandb
  - _self_
  - cell: null              # cell=3hz_substituted: freq and obs (some also the controller) of one grid cell
  - experiment: null        # multiruns: monoped_grid | biped_grid | smoke_grid | mass_sensitivity |
                            # mass_sensitivity_smoke | learner_check | budget_study | budget_study_smoke,
                            # and fidelity (docs/experiments.md)
  - override hydra/job_logging: console   # no log file from Hydra: runners.train writes train.log
  - override hydra/sweeper: checked       # a multirun's jobs all checked before the first starts

freq: 5                     # control frequency ν_c in Hz: any divisor of 600 (study: 20, 10, 5, 3)
seed: 0
seeds: null                 # e.g. [0,1,2,3,4]: train these seeds together in one process (muscoord.learners.packed), each
                            # its own run in its seed<s> folder (a solo run is a pack of one)
total_frames: 100000        # control steps of training, the same for every controller
device: auto                # auto: cuda when present, else cpu
num_envs: 1                 # training envs per seed: 1 (more envs: train more seeds together, seeds=[...])
frames_per_batch: 1         # env steps, then utd_ratio x this many gradient steps. 1: experiment §7 (an update right
                            # after each env step); more is a speed option and a deviation (a frozen policy acts)
metrics_interval: 50        # frames per metrics.csv row
deterministic: false        # true: deterministic torch kernels (CPU runs are already repeatable)
resume: auto                # auto: continue a run folder's checkpoint | never: refuse to reuse a folder
progress: true              # tqdm progress bar

eval:
  interval: 5000            # frames between evaluations during training
  episodes: 10              # deterministic episodes per periodic evaluation (batched)
  final_episodes: 100       # episodes of the final evaluation (docs/experiment.md §8)
  final_stochastic: true    # also evaluate the stochastic policy on the same terrains (noise robustness)
  num_threads: null         # torch threads of every evaluation (periodic, budgets, final; runners.evaluate too); null:
                            # algo.num_threads'. The actor's matmuls round with the thread count, training's do not
                            # (muscoord/threads.py): algo.num_threads=2 eval.num_threads=1 computes what 1 thread does
  seed_offset: 1000000      # eval terrain seeds: offset + 4 seed + 0..3 (muscoord.evaluation.eval_seeds); seeds stay below it
  at_frames: null           # budgets of a full evaluation (the final one's terrains, final_episodes, deterministic and
                            # stochastic) into results_at/<frames>.json, e.g. [25000,50000,100000]; null: [total_frames].
                            # total_frames always has one (it is results.json too); a budget above it waits for an extension

checkpoint:
  interval: 5000            # frames between atomic checkpoints
  replay_buffer: true       # keep the replay buffer in the checkpoint (exact resume)

# a learner's run_suffix (conf/algo/sb3_sac.yaml: -sb3; none for algo=sac) keeps its folders and
# names apart from TorchRL SAC's: outputs/runs/monoped/nominal/5hz/mc-sb3/seed0
run_name: ${task.name}-${obs.name}-${freq}hz-${controller.tag}${oc.select:algo.run_suffix,""}-s${seed}
run_group: ${task.name}-${obs.name}-${freq}hz-${controller.tag}${oc.select:algo.run_suffix,""}

hydra:
  run:
    dir: outputs/runs/${task.name}/${obs.name}/${freq}hz/${controller.tag}${oc.select:algo.run_suffix,""}/seed${seed}
  sweep:
    dir: outputs/sweeps
    subdir: ${task.name}/${obs.name}/${freq}hz/${controller.tag}${oc.select:algo.run_suffix,""}/seed${seed}
  job:
    chdir: false
  # Hydra would write .hydra/ before any check; runners.train writes it (config.yaml,
  # hydra.yaml, overrides.yaml) once the folder is accepted, so a refused run touches nothing
  output_subdir: null
