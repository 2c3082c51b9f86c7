"""Train one policy: `python -m runners.train controller=mc obs=delayed freq=5 seed=3`.

Hydra composes conf/config.yaml; the run folder is
outputs/runs/<task>/<obs>/<freq>hz/<controller>/seed<seed> (multirun:
outputs/sweeps/...). Starting the same command again resumes from the folder's last
checkpoint (resume=auto), or skips a finished run.
"""

from __future__ import annotations

import os
import sys

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from muscoord.config import CONF_DIR, ConfigError
from muscoord.training import TrainingError, run_training


def torch_threads(launcher) -> int:
    """Threads per run: the cores divided among parallel joblib jobs, a submitit task's
    cpus_per_task, or every core for a single run."""
    cores = os.cpu_count() or 1
    if launcher.get("n_jobs") not in (None, -1):
        return max(1, cores // int(launcher.n_jobs))
    if launcher.get("cpus_per_task"):
        return int(launcher.cpus_per_task)
    return cores


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def main(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    run_dir = hydra_cfg.runtime.output_dir
    torch.set_num_threads(torch_threads(hydra_cfg.launcher))
    try:
        results = run_training(cfg, run_dir)
    except (ConfigError, TrainingError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2 if isinstance(err, ConfigError) else 1)
    print(f"{run_dir}: success {100 * results['success_rate']:.0f}%, normalized return "
          f"{results['normalized_return_mean']:.3f} ± {results['normalized_return_std']:.3f}")
    return float(results["normalized_return_mean"])


if __name__ == "__main__":
    main()
