"""A run tree's evaluations and policies, published into the repository (runners.fidelity publish).

    publish(runs, dest)                  # per run below `runs`: config.yaml, results_at/, policy.pt into dest
    publish(runs, dest, policies=False)  # config.yaml and results_at/ only (a comparison's numbers)

Copies what a results page is built from and nothing a run needs to go on: per run its
config.yaml, its full evaluations (results_at/<frames>.json and <frames>.episodes.csv, a few KB
each) and its policy exported by `muscoord.policies.export_policy` (the actor alone, ~0.3 MB);
never checkpoint.pt (at 1M frames it holds a ~130 MB replay buffer) or metrics.csv.

A run's config.yaml is the one of its first start (a resumed run keeps its own), so it may not
say what later starts changed that a resume may change, such as the torch threads of its
evaluations (eval.num_threads), whose last digits they are. `eval_threads` writes the count the
run's evaluations computed on into each published config.yaml, so that `runners.evaluate`
scores an exported policy on those threads and re-measures its budget to the last digit.

The exported policy is one the run was evaluated at: its latest checkpoint's when that lies at a
budget of results_at/ (a checkpoint is written just before each budget's evaluation), else the
policy published before is kept (a first publish exports whatever checkpoint there is). So
policy.pt does not churn between budgets, and scoring it (runners.evaluate) re-measures a
budget of the page.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from omegaconf import OmegaConf

from muscoord.checkpoint import write_atomic
from muscoord.config import ConfigError
from muscoord.policies import POLICY, export_policy
from muscoord.rundir import CONFIG, RESULTS_AT


def evaluated_runs(runs: Path) -> list[Path]:
    """The run folders below `runs` that publish copies: a config.yaml and a results_at/ (made at
    the first budget's full evaluation), outside any report folder; sorted."""
    return [config.parent for config in sorted(runs.rglob(CONFIG))
            if (config.parent / RESULTS_AT).is_dir() and "report" not in config.parent.relative_to(runs).parts]


def _budgets(results_at: Path) -> set[int]:
    """The budgets (frames) of a results_at/ folder's <frames>.json files; empty where it is none."""
    return {int(f.stem) for f in results_at.glob("*.json") if f.stem.isdigit()} if results_at.is_dir() else set()


def unpublished(runs: str | Path, dest: str | Path) -> dict[tuple[str, int], int]:
    """{(a run's folder below `runs` without its seed folder, frames): how many of its runs} for every
    full evaluation below `runs` that `dest` does not hold yet (what `publish` would add)."""
    runs, dest = Path(runs), Path(dest)
    missing: dict[tuple[str, int], int] = {}
    for folder in evaluated_runs(runs) if runs.is_dir() else []:
        rel = folder.relative_to(runs)
        for frames in sorted(_budgets(folder / RESULTS_AT) - _budgets(dest / rel / RESULTS_AT)):
            key = (rel.parent.as_posix(), frames)
            missing[key] = missing.get(key, 0) + 1
    return missing


def published_config(config: Path, eval_threads: int | None) -> bytes:
    """The bytes of the run config.yaml at `config` as published: as the run saved it, or with
    eval.num_threads: `eval_threads`."""
    if eval_threads is None:
        return config.read_bytes()
    cfg = OmegaConf.load(config)
    OmegaConf.update(cfg, "eval.num_threads", int(eval_threads), force_add=True)
    return OmegaConf.to_yaml(cfg).encode()


def publish(runs: str | Path, dest: str | Path, policies: bool = True, eval_threads: int | None = None) -> list[Path]:
    """Copy every run below `runs` (a folder with config.yaml and results_at/) into `dest` at the
    same relative path: config.yaml, results_at/*.json and *.episodes.csv, and (with `policies`) its
    exported policy (policy.pt: of its latest checkpoint where that is at an evaluated budget, else
    the one published before is kept). `eval_threads`: the torch threads every run's evaluations
    computed on, written into each config.yaml as eval.num_threads (None: the config as the run
    saved it). The run folders written."""
    runs, dest = Path(runs), Path(dest)
    if not runs.is_dir():
        raise ConfigError(f"{runs} is not a folder of runs")
    folders = evaluated_runs(runs)
    for folder in folders:  # all checked before any is written
        lost = sorted(_budgets(dest / folder.relative_to(runs) / RESULTS_AT) - _budgets(folder / RESULTS_AT))
        if lost:
            raise ConfigError(f"{dest / folder.relative_to(runs) / RESULTS_AT} holds budgets {lost} that {folder} "
                              f"has not evaluated (another run's, published before): publishing would delete them; "
                              f"publish into another folder, or remove those files first if they are to go")
    done = []
    for folder in folders:
        target = dest / folder.relative_to(runs)
        shutil.rmtree(target / RESULTS_AT, ignore_errors=True)
        (target / RESULTS_AT).mkdir(parents=True)
        for f in sorted((folder / RESULTS_AT).iterdir()):
            if f.suffix in (".json", ".csv") and not f.name.startswith("."):
                shutil.copyfile(f, target / RESULTS_AT / f.name)
        if policies:
            budgets = _budgets(target / RESULTS_AT)
            with tempfile.TemporaryDirectory(dir=target) as fresh:
                if export_policy(folder, fresh) in budgets or not (target / POLICY).exists():
                    os.replace(Path(fresh) / POLICY, target / POLICY)
        config = published_config(folder / CONFIG, eval_threads)  # once, whole (export_policy's copy is the same bytes)
        write_atomic(target / CONFIG, lambda f: f.write(config))
        done.append(target)
    if not done:
        raise ConfigError(f"no run with {RESULTS_AT}/ below {runs}")
    return done
