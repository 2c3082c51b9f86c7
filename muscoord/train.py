"""Train runs: the one entry above the learners (`python -m runners.train` calls `run`).

    run(cfg, [".../seed0"])                              # a solo run (a pack of one)
    run(cfg, [".../seed0", ".../seed1"], seeds=[0, 1])   # a pack: one process, one folder each

In this order, so that a refused run touches nothing:
1. the learner named by `algo.name` (`LEARNERS`) is looked up and checks the pack it is
   given (SB3 trains one seed per process);
2. `plan` validates every member's config and reads every folder without writing: one bad
   config, or one folder holding another config, refuses the whole pack (ConfigError); a
   complete member (results.json) is skipped, the others train together;
3. `rundir.claim` makes and locks the folders (FolderInUse names a live holder; a
   ConfigError from here on removes the folders this call made);
4. the learner builds, writes each config.yaml, calls `on_accept()` (runners.train writes
   Hydra's record then), resumes each member from its checkpoint and trains;
5. SIGTERM/SIGINT/SIGUSR2 stop the run at the next step with a checkpoint and raise
   RunStopped (muscoord.stopping); a Python handler that was there before is called then.
A member a non-finite loss stopped is a TrainingError once the others are done.
"""

from __future__ import annotations

import logging
from pathlib import Path
from types import ModuleType
from typing import Callable

from omegaconf import DictConfig

from muscoord.checks import resolve_device, validate
from muscoord.config import ConfigError, check_choice
from muscoord.evaluation import eval_seeds
from muscoord.learners import packed, sb3
from muscoord.packing import check_pack, check_seeds, member_config
from muscoord.rundir import RUN_LOG, TrainingError, claim, finished_run, remove_if_empty
from muscoord.stopping import RunStopped, StopSignals

log = logging.getLogger(RUN_LOG)

# algo.name -> the learner's module: check(cfg, seeds) and train(folders, device, cleanup, stop, on_accept)
LEARNERS: dict[str, ModuleType] = {packed.NAME: packed, sb3.NAME: sb3}


def learner_of(cfg: DictConfig) -> ModuleType:
    name = str(cfg.algo.get("name", None) or packed.NAME)
    check_choice("algo.name", name, tuple(LEARNERS))
    return LEARNERS[name]


def plan(cfg: DictConfig, seeds, run_dirs) -> tuple[list[tuple[int, DictConfig, Path]], dict[int, dict]]:
    """Read-only: ([(seed, config, folder)] of the members to train, {seed: results} of the
    complete ones). Every member's config is validated and every folder checked before any
    is written: one bad config or one folder of another config refuses the whole pack."""
    seeds, run_dirs = check_pack(cfg, seeds, run_dirs)
    todo, done, refused = [], {}, []
    for seed, run_dir in zip(seeds, run_dirs):
        member_cfg = member_config(cfg, seed)
        validate(member_cfg)
        eval_seeds(seed, int(member_cfg.eval.seed_offset))  # its evaluation terrains are no one's training ones
        try:
            results = finished_run(member_cfg, run_dir)
        except ConfigError as err:
            refused.append((seed, str(err)))
            continue
        if results is None:
            todo.append((seed, member_cfg, run_dir))
        else:
            done[seed] = results
    if refused and len(seeds) == 1:  # a solo run: its own reason
        raise ConfigError(refused[0][1])
    if refused:
        reasons = " | ".join(f"seed {seed}: {reason}" for seed, reason in refused)
        raise ConfigError(f"pack of seeds {seeds} refused, nothing was written: {reasons}")
    return todo, done


def run(cfg: DictConfig, run_dirs, seeds=None, on_accept: Callable[[], None] | None = None) -> list[dict]:
    """Train `seeds` (default: [cfg.seed]) of cfg, seed k in run_dirs[k]; each seed's results
    dict in the order of the seeds (a complete run's as it was)."""
    run_dirs = [Path(d) for d in run_dirs]
    try:
        learner = learner_of(cfg)
        validate(cfg)
        learner.check(cfg, seeds)
        seeds = [int(cfg.seed)] if seeds is None else seeds
        device = resolve_device(str(cfg.device))
        todo, done = plan(cfg, seeds, run_dirs)
    except ConfigError:
        if len(run_dirs) == 1:
            remove_if_empty(run_dirs[0])  # an empty folder made for this command (by Hydra)
        raise
    seeds = check_seeds(seeds)  # as plan read them
    if todo:
        with claim(todo) as (folders, finished, cleanup):
            done.update(finished)
            if folders:
                stop = cleanup.enter_context(StopSignals())
                try:
                    done.update(learner.train(folders, device, cleanup, stop, on_accept))
                except RunStopped:
                    stop.call_previous()  # e.g. submitit's requeue, now that the checkpoints are written
                    raise
                if stop.requested:  # it came during the final evaluation, which then finished
                    log.info("%s came during the final evaluation: the run finished all the same", stop.name)
    failed = [f"seed {seed}: {done[seed]['error']}" for seed in seeds if "error" in done[seed]]
    if failed and len(seeds) == 1:
        raise TrainingError(done[seeds[0]]["error"])  # a solo run (a pack of one)
    if failed:
        raise TrainingError(f"{len(failed)} of {len(seeds)} members stopped: {' | '.join(failed)}")
    return [done[seed] for seed in seeds]


def run_one(cfg: DictConfig, run_dir, on_accept: Callable[[], None] | None = None) -> dict:
    """The results dict of cfg's solo run (seed cfg.seed) in run_dir."""
    return run(cfg, [run_dir], on_accept=on_accept)[0]
