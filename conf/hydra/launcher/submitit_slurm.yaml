# A Slurm cluster (hydra-submitit-launcher): one job array, one task per job. The grids'
# jobs are packs: one process training the 5 seeds of a cell (seeds=[0,1,2,3,4]), so the
# figures below are for a pack of 5 (a solo job, seeds=null seed=N, needs less of each).
# A job killed by its time limit or preempted is requeued (max_num_timeout times) and
# every member resumes from its own checkpoint, since runners.train resumes by default.
# Typical overrides: hydra.launcher.partition=cpu hydra.launcher.account=myproj
# Before a launch (docs/experiments.md, "On a Slurm cluster"): the checkout, its venv and the outputs on storage the
# compute nodes share; the launch itself waits on the login node until every job ends (run it in tmux or screen).
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 360            # 6 h per pack; 100k frames x 5 learners take ~1.6 h at 2 threads (derived: 8.4 ms
                            # wall per learner-frame on a 2-core EPYC, plus evaluations; docs/experiments.md
                            # "How long the study takes", docs/benchmarks.md "Timings at a glance" row E1)
cpus_per_task: 2            # torch threads of the pack follow this (its K learners' batched matmuls)
gpus_per_node: null
tasks_per_node: 1
mem_gb: 4                   # a pack of 5: 0.45 GB measured at a tiny budget (biped), + its 5 replay
                            # buffers at 100k frames, <= 0.4 GB (biped, mirrored; derived)
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
partition: null
qos: null
comment: null
constraint: null
exclude: null
gres: null
cpus_per_gpu: null
gpus_per_task: null
mem_per_gpu: null
mem_per_cpu: null
account: null
signal_delay_s: 120
max_num_timeout: 5          # requeues after timeout or preemption
additional_parameters: {}
array_parallelism: 256      # jobs (packs) at once
setup: null
