# A Slurm cluster (hydra-submitit-launcher): one job array, one task per run.
# A run killed by its time limit or preempted is requeued (max_num_timeout times) and
# resumes from its checkpoint, since runners.train resumes a run folder by default.
# Typical overrides: hydra.launcher.partition=cpu hydra.launcher.account=myproj
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 720            # 12 h per run; a 100k-frame run takes about 1-2 h on 2 cores
cpus_per_task: 2            # torch threads per run follow this
gpus_per_node: null
tasks_per_node: 1
mem_gb: 8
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
array_parallelism: 256      # runs at once
setup: null
