"""The jobs of an experiment grid, as Hydra's basic sweeper expands them.

`grid_jobs("monoped_grid")` composes conf/config.yaml with `experiment=monoped_grid`,
reads its `hydra.sweeper.params` and expands them exactly as Hydra's BasicSweeper does
(the cartesian product), returning one override list per job. `job_folder` gives the
run folder each job writes, so a grid's progress can be read off the disk.
"""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf, open_dict

from muscoord.config import CONF_DIR, group_options, load_group


def sweep_params(experiment: str, overrides=()) -> dict[str, str]:
    """The experiment's `hydra.sweeper.params` (key -> comma-separated values)."""
    load_group("experiment", experiment)  # a clear error for an unknown experiment
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[f"experiment={experiment}", *overrides], return_hydra_config=True)
    return {str(k): str(v) for k, v in cfg.hydra.sweeper.params.items()}


def grid_jobs(experiment: str, overrides=()) -> list[list[str]]:
    """One override list per job, e.g. ['controller=mc', 'freq=20', 'obs=nominal', 'seed=0']."""
    params = sweep_params(experiment, overrides)
    parsed = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()])
    batches = BasicSweeper.split_arguments(parsed, None)
    return [list(job) for batch in batches for job in batch]


def job_folders(experiment: str, jobs) -> list[Path]:
    """The folder each grid job writes: hydra.sweep.dir / hydra.sweep.subdir, resolved."""
    folders = []
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for job in jobs:
            cfg = compose("config", overrides=[f"experiment={experiment}", *job], return_hydra_config=True)
            sweep = OmegaConf.to_container(cfg.hydra.sweep, resolve=False)
            with open_dict(cfg):
                del cfg["hydra"]
                cfg["_sweep"] = sweep  # resolve the hydra-relative paths against the job's config
            folders.append(Path(str(cfg._sweep.dir)) / str(cfg._sweep.subdir))
    return folders


def job_folder(experiment: str, job: list[str]) -> Path:
    return job_folders(experiment, [job])[0]


def experiments() -> list[str]:
    return group_options("experiment")
