"""The jobs of an experiment grid, as Hydra's basic sweeper expands them.

`grid_jobs("monoped_grid")` composes conf/config.yaml with `experiment=monoped_grid`,
reads its `hydra.sweeper.params` and expands them exactly as Hydra's BasicSweeper does
(the cartesian product), returning one override list per job. `job_folder` gives the
run folder each job writes, so a grid's progress can be read off the disk.
"""

from __future__ import annotations

import copy
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import OverrideType
from omegaconf import DictConfig, OmegaConf, open_dict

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
    """The folder each grid job writes: hydra.sweep.dir / hydra.sweep.subdir, resolved.

    Composing costs ~0.2 s, so the config is composed once per distinct set of config
    group choices (controller=mc, obs=nominal, ...) and each job's plain value overrides
    (freq=20, seed=3, task.density=1000) are applied on top, as Hydra applies them after
    the defaults list, and taken back after the job's folder is read. A job with any
    other kind of override (+key, ~key, key@package) or a value for a hydra field is
    composed on its own.
    """
    parser = OverridesParser.create()
    by_groups: dict[tuple[str, ...], tuple[DictConfig, dict]] = {}
    folders = []
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for job in jobs:
            job = list(job)
            overrides = parser.parse_overrides(job)
            groups = tuple(o.input_line for o in overrides if _is_group(o.key_or_group))
            values = [o for o in overrides if not _is_group(o.key_or_group)]
            plain = all(o.type == OverrideType.CHANGE and o.package is None for o in overrides)
            if not plain or any(o.key_or_group.startswith("hydra.") for o in values):
                folders.append(_sweep_folder(*_split_hydra(_compose(experiment, job))))
                continue
            if groups not in by_groups:
                by_groups[groups] = _split_hydra(_compose(experiment, list(groups)))
            cfg, sweep = by_groups[groups]
            before = [(o.key_or_group, copy.deepcopy(OmegaConf.select(cfg, o.key_or_group))) for o in values]
            for o in values:
                OmegaConf.update(cfg, o.key_or_group, o.value(), merge=True)
            folders.append(_sweep_folder(cfg, sweep))
            for key, value in reversed(before):  # the shared config as composed, for the next job
                OmegaConf.update(cfg, key, value, merge=False)
    return folders


def _compose(experiment: str, overrides: list[str]) -> DictConfig:
    return compose("config", overrides=[f"experiment={experiment}", *overrides], return_hydra_config=True)


def _is_group(key: str) -> bool:
    """Whether `key` names a config group: a folder of conf/ (`controller`) or a nested
    group (`hydra/launcher`, whose options may come from a plugin)."""
    return "/" in key or (CONF_DIR / key).is_dir()


def _split_hydra(cfg: DictConfig) -> tuple[DictConfig, dict]:
    """(the job's config without its hydra node, hydra.sweep unresolved)."""
    sweep = OmegaConf.to_container(cfg.hydra.sweep, resolve=False)
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg, sweep


def _sweep_folder(cfg: DictConfig, sweep: dict) -> Path:
    with open_dict(cfg):
        cfg["_sweep"] = sweep  # resolve the hydra-relative paths against the job's config
    return Path(str(cfg._sweep.dir)) / str(cfg._sweep.subdir)


def job_folder(experiment: str, job: list[str]) -> Path:
    return job_folders(experiment, [job])[0]


def experiments() -> list[str]:
    return group_options("experiment")
