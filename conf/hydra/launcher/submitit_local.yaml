# The submitit machinery on this machine: the same code path as Slurm (pickled jobs,
# requeue-on-timeout), jobs (packs or solo runs) as local processes. Good for trying a
# cluster setup.
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 720
cpus_per_task: 1
gpus_per_node: 0
tasks_per_node: 1
mem_gb: 4
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
