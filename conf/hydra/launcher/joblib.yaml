# Parallel jobs on one machine (hydra-joblib-launcher). A job is one process: a solo run,
# or a pack (seeds=[...], the grids' default) training its K seeds' learners together.
# Each job gets cpu_count / n_jobs torch threads (runners.train reads n_jobs), so jobs do
# not oversubscribe the cores. Change with hydra.launcher.n_jobs=K.
_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
n_jobs: 2                   # concurrent processes (packs or solo runs): one per core, 1 torch thread each
backend: null
prefer: processes
require: null
verbose: 0
timeout: null
pre_dispatch: 2*n_jobs
batch_size: auto
temp_folder: null
max_nbytes: null
mmap_mode: r
