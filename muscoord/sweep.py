"""A multirun's jobs checked together, before the first one starts (no torch).

    refusals([["freq=20"], ["freq=7"]], compose)
    -> ["job #1 (freq=7): freq 7 Hz does not divide the 600 Hz simulation rate; ..."]

`hydra_plugins/muscoord_sweeper` (the sweeper of conf/config.yaml) calls this with Hydra's
own composition of each job (the grid listing, muscoord.grid, names a refused job with the
same `job_label`), so `python -m runners.train -m freq=20,7` is refused at once,
naming job #1's value, instead of after job #0 has trained for hours. A job is refused
here for what runners.train would refuse it at its start for (`checks.validate`, the
seeds), except that a cuda device is looked for where the job runs, not here; and so are
two jobs whose runs would share a folder (`-m task.density=900,1100` with a
hydra.sweep.subdir that does not name the density), the second of which would otherwise be
refused only once the first is finished. A folder already holding another config is the
job's own check, as the folder may change before the job starts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from hydra.errors import HydraException
from omegaconf import DictConfig, open_dict
from omegaconf.errors import OmegaConfBaseException

from muscoord.checks import validate
from muscoord.config import ConfigError
from muscoord.packing import command_line_seeds, override_key, override_keys, pack_folders


def refusals(jobs: Sequence[Sequence[str]], compose: Callable[[list[str]], DictConfig],
             swept: set[str] | None = None) -> list[str]:
    """One line per refused job, `job #<n> (<its overrides>): <why>`, numbered as Hydra's
    launch log numbers them; [] when every job may start.

    `compose(job)` gives a job's whole config, its hydra node included (Hydra's
    `config_loader.load_sweep_config`). `swept`: the keys whose overrides a line names
    (default: those whose values differ between the jobs, `swept_keys`)."""
    swept = swept_keys(jobs) if swept is None else swept
    lines = []
    owners: dict[Path, int] = {}
    for number, job in enumerate(jobs):
        label = job_label(number, job, swept)
        try:
            cfg = compose(list(job))
            keys = override_keys(cfg.hydra.overrides.task)
            folder = _job_folder(cfg)
            with open_dict(cfg):
                del cfg["hydra"]
            seeds = start_check(cfg, keys)
        except ConfigError as err:
            lines.append(f"{label}: {err}")
            continue
        except HydraException as err:  # a config group option that does not exist, a bad override
            lines.append(f"{label}: {hydra_line(err)}")
            continue
        if folder is None:
            continue
        for run in [folder] if seeds is None else pack_folders(folder, seeds)[1]:
            if run in owners:
                lines.append(f"{label}: its run folder {run} is job #{owners[run]}'s too; give each run its own "
                             f"(name the swept key in hydra.sweep.subdir; no seed in two packs)")
            else:
                owners[run] = number
    return lines


def start_check(cfg: DictConfig, keys: set[str]) -> list[int] | None:
    """What runners.train checks at a job's start, but for a cuda device's presence: its
    seeds (None for a solo job), or ConfigError. `cfg` without its hydra node, `keys` the
    keys its overrides set (muscoord.packing.override_keys)."""
    seeds = command_line_seeds(cfg, keys)
    validate(cfg, device_here=False)
    return seeds


def job_label(number: int, job: Sequence[str], swept: set[str] | None = None) -> str:
    """`job #3 (freq=7 obs=delayed)`: Hydra's number of the job and its overrides of the
    `swept` keys (all of them when None, or when it has none)."""
    shown = [o for o in job if swept is None or override_key(o) in swept] or list(job)
    return f"job #{number} ({' '.join(shown)})"


def swept_keys(jobs: Sequence[Sequence[str]]) -> set[str]:
    """The keys whose overrides differ between jobs (a sweep's axes)."""
    values: dict[str, set[str]] = {}
    for job in jobs:
        for override in job:
            values.setdefault(override_key(override), set()).add(override)
    return {key for key, seen in values.items() if len(seen) > 1}


def hydra_line(err: HydraException) -> str:
    """Hydra's composition error in one line: its first line, with the options it lists
    (`Available options in 'group':`, one per line) or its advice (`To append ...`)."""
    lines = [line.strip() for line in str(err).strip().splitlines()]
    out = lines[0]
    heads = [n for n, line in enumerate(lines) if line.startswith("Available options")]
    if heads:
        options = []
        for line in lines[heads[0] + 1:]:
            if not line or line.endswith(":"):
                break
            options.append(line)
        out += f"; allowed: {', '.join(options)}"
    return out + "".join(f"; {line}" for line in lines[1:] if line.startswith("To append"))


def _job_folder(cfg: DictConfig) -> Path | None:
    """hydra.sweep.dir / hydra.sweep.subdir as the job will resolve them, or None where they
    need what only the launcher sets (${hydra.job.num}, Hydra's default subdir)."""
    try:
        return Path(str(cfg.hydra.sweep.dir)) / str(cfg.hydra.sweep.subdir)
    except OmegaConfBaseException:
        return None


def refusal_summary(refused: int, jobs: int) -> str:
    """The last line under a sweep's refusals."""
    return (f"the sweep was refused before any of its {jobs} jobs started ({refused} refused; nothing was "
            f"written): fix the value{'s' if refused > 1 else ''} above and run the same command again")
