"""The jobs of an experiment grid, as Hydra's basic sweeper expands them, and their runs.

`grid_jobs("monoped_grid")` composes conf/config.yaml with `experiment=monoped_grid`,
reads its `hydra.sweeper.params` and expands them with the command line's overrides
exactly as Hydra's BasicSweeper does (the cartesian product, a command-line value
replacing a swept one), returning one override list per job. The grids pack their
seeds (`seeds=[0,1,2,3,4]`: one job, one process, five runs), so `grid_runs` expands
each job into its runs: a solo job's one run in Hydra's job folder, a pack's members in
the folders `muscoord.packing.pack_folders` gives them (the solo folders .../seed<s>), so a
grid's progress is read off the disk per seed.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import OverrideType
from omegaconf import DictConfig, OmegaConf, open_dict

from muscoord.config import CONF_DIR, ConfigError, group_options, load_group
from muscoord.packing import override_keys, pack_folders
from muscoord.sweep import job_label, start_check, swept_keys


@dataclass(frozen=True)
class Run:
    """One run of a grid job: its seed, its run folder and, for a pack member, the pack's folder."""

    job: tuple[str, ...]  # the job's overrides, as runners.train gets them
    seed: int
    folder: Path
    pack: Path | None = None  # .../seeds0-1-2-3-4 (Hydra's record, pack.log); None for a solo job
    total_frames: int | None = None  # the job's budget (frames); a run complete at fewer is not done


def sweep_params(experiment: str, overrides=()) -> dict[str, str]:
    """The experiment's `hydra.sweeper.params` (key -> comma-separated values), composed with
    the overrides that are not sweeps (as Hydra composes a multirun's config)."""
    load_group("experiment", experiment)  # a clear error for an unknown experiment
    fixed = [o.input_line for o in OverridesParser.create().parse_overrides(list(overrides))
             if not o.is_sweep_override()]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[f"experiment={experiment}", *fixed], return_hydra_config=True)
    return {str(k): str(v) for k, v in cfg.hydra.sweeper.params.items()}


def grid_jobs(experiment: str, overrides=()) -> list[list[str]]:
    """One override list per job, e.g. ['controller=mc', 'freq=20', 'obs=nominal', 'seeds=[0,1,2,3,4]'].

    As BasicSweeper.sweep: the sweeper's params, then the command line's task overrides
    (hydra.* ones configure Hydra, not a job), a later value of a key replacing an earlier."""
    params = sweep_params(experiment, overrides)
    parser = OverridesParser.create()
    task = [o.input_line for o in parser.parse_overrides(list(overrides)) if not o.is_hydra_override()]
    parsed = parser.parse_overrides([*(f"{k}={v}" for k, v in params.items()), *task])
    batches = BasicSweeper.split_arguments(parsed, None)
    return [list(job) for batch in batches for job in batch]


def job_folders(experiment: str, jobs, hydra_overrides=()) -> list[Path]:
    """Hydra's job folder of each job: hydra.sweep.dir / hydra.sweep.subdir, resolved (a pack's
    members live beside it: `grid_runs`)."""
    return [_sweep_folder(cfg, sweep) for _, cfg, sweep in _job_configs(experiment, jobs, hydra_overrides)]


def grid_runs(experiment: str, jobs, hydra_overrides=()) -> list[Run]:
    """Every run of these jobs, job by job: a solo job's run in its job folder, a packed job's
    members (seeds=[...]) in their solo folders. ConfigError for the first job runners.train
    refuses before training (`checks.validate`, a bad seeds list, seeds together with seed=),
    named as the sweep's check names it (muscoord.sweep). `hydra_overrides`: the command
    line's hydra.* values (hydra.sweep.dir=...), as the launch had them."""
    runs = []
    swept = swept_keys(jobs)
    for number, (job, cfg, sweep) in enumerate(_job_configs(experiment, jobs, hydra_overrides)):
        folder = _sweep_folder(cfg, sweep)
        try:
            seeds = start_check(cfg, override_keys(job))
        except ConfigError as err:
            raise ConfigError(f"{job_label(number, job, swept)}: {err}") from None
        if seeds is None:
            runs.append(Run(tuple(job), int(cfg.seed), folder, total_frames=int(cfg.total_frames)))
            continue
        pack, members = pack_folders(folder, seeds)
        runs += [Run(tuple(job), seed, member, pack, int(cfg.total_frames)) for seed, member in zip(seeds, members)]
    return runs


def _job_configs(experiment: str, jobs, hydra_overrides=()):
    """(job, its config without the hydra node, hydra.sweep unresolved) for each job.

    Composing costs ~0.2 s, so the config is composed once per distinct set of config
    group choices (controller=mc, obs=nominal, ...) and each job's plain value overrides
    (freq=20, seeds=[0,1], task.density=1000) are applied on top, as Hydra applies them
    after the defaults list, and taken back after the job is read. A job with any other
    kind of override (+key, ~key, key@package) or a value for a hydra field is composed
    on its own. A config is only good until the next job's is yielded.
    """
    parser = OverridesParser.create()
    by_groups: dict[tuple[str, ...], tuple[DictConfig, dict]] = {}
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for job in jobs:
            job = list(job)
            overrides = parser.parse_overrides(job)
            groups = tuple(o.input_line for o in overrides if _is_group(o.key_or_group))
            values = [o for o in overrides if not _is_group(o.key_or_group)]
            plain = all(o.type == OverrideType.CHANGE and o.package is None for o in overrides)
            if not plain or any(o.key_or_group.startswith("hydra.") for o in values):
                yield (job, *_split_hydra(_compose(experiment, [*job, *hydra_overrides])))
                continue
            if groups not in by_groups:
                by_groups[groups] = _split_hydra(_compose(experiment, [*groups, *hydra_overrides]))
            cfg, sweep = by_groups[groups]
            before = [(o.key_or_group, copy.deepcopy(OmegaConf.select(cfg, o.key_or_group))) for o in values]
            for o in values:
                OmegaConf.update(cfg, o.key_or_group, o.value(), merge=True)
            yield job, cfg, sweep
            for key, value in reversed(before):  # the shared config as composed, for the next job
                OmegaConf.update(cfg, key, value, merge=False)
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
    """Hydra's job folder of one job."""
    return job_folders(experiment, [job])[0]


def experiments() -> list[str]:
    return group_options("experiment")
