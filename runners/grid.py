"""List an experiment grid's runs and how far each got, without running anything.

    python -m runners.grid experiment=monoped_grid            # 600 runs (120 packs), one line each
    python -m runners.grid experiment=biped_grid --summary    # counts only

Each line: status (done | partial <frames> | pending; a run complete at a smaller budget
than the job's total_frames is partial at that budget, which the launch extends), the run
folder, the pack it trains in (`pack seeds0-1-2-3-4`, `solo` for a job of one seed), the
job's overrides. The jobs
are those `python -m runners.train -m experiment=<name>` launches (Hydra's basic sweeper
expansion of the experiment's hydra.sweeper.params and the overrides given); a packed
job (seeds=[...]) is one line per member, in the member's own folder. A job the launch
would refuse (a bad value, muscoord.sweep) is named in one `error:` line, exit code 2.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from hydra.errors import HydraException

from muscoord.config import ConfigError
from muscoord.grid import experiments, grid_jobs, grid_runs
from muscoord.sweep import hydra_line


def status(folder: Path, total_frames: int | None = None) -> str:
    """'done', 'partial <frames>' or 'pending' of one run folder. A run complete at a smaller
    budget than the job's `total_frames` (its results.json says so) is partial at that budget:
    the launch extends it."""
    results = folder / "results.json"
    if results.exists():
        try:
            done = json.loads(results.read_text()).get("total_frames")
        except (OSError, ValueError, AttributeError):
            done = None  # unreadable: the launch names it; the listing reads it as complete
        if total_frames is not None and done is not None and int(done) < total_frames:
            return f"partial {int(done)}"
        return "done"
    metrics = folder / "metrics.csv"
    if metrics.exists():
        with metrics.open() as f:
            rows = list(csv.DictReader(f))
        return f"partial {rows[-1]['frames'] if rows else 0}"
    return "pending"


def tally(states: list[str]) -> dict[str, int]:
    """{"done", "partial", "pending": how many of `status`'s answers are each}."""
    counts = {"done": 0, "partial": 0, "pending": 0}
    for state in states:
        counts[state.split()[0]] += 1
    return counts


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m runners.grid", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("experiment", help="experiment=<name>: " + ", ".join(experiments()))
    parser.add_argument("overrides", nargs="*", help="extra overrides, as for runners.train: the launch's own, "
                        "hydra/launcher=... and hydra.launcher.* included")
    parser.add_argument("--summary", action="store_true", help="print only the counts")
    args = parser.parse_args(argv)
    name = args.experiment.removeprefix("experiment=")
    try:
        jobs = grid_jobs(name, args.overrides)
        # hydra/launcher=joblib and hydra.launcher.n_jobs=4 as well as hydra.sweep.dir=...: the
        # launch's own hydra overrides compose with every job (its folders are hydra.sweep's)
        runs = grid_runs(name, jobs, [o for o in args.overrides if o.lstrip("+~").startswith(("hydra.", "hydra/"))])
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except HydraException as err:  # a config group option that does not exist, a bad override
        hint = ""
        if "'hydra.launcher." in str(err) and not any(o.startswith("hydra/launcher=") for o in args.overrides):
            hint = ("; Hydra's basic launcher has no such option: name the launcher it belongs to, e.g. "
                    "hydra/launcher=joblib hydra.launcher.n_jobs=4, as for the launch")
        print(f"error: {hydra_line(err)}{hint}", file=sys.stderr)
        sys.exit(2)
    states = [status(run.folder, run.total_frames) for run in runs]
    counts = tally(states)
    for run, state in zip(runs, states):
        if not args.summary:
            pack = f"pack {run.pack.name}" if run.pack is not None else "solo"
            print(f"{state:<14} {run.folder}  {pack:<20} {' '.join(run.job)}")
    packs = len({run.pack for run in runs if run.pack is not None})
    print(f"{name}: {len(jobs)} jobs ({packs} packs), {len(runs)} runs: {counts['done']} done, "
          f"{counts['partial']} partial, {counts['pending']} pending")


if __name__ == "__main__":
    main()
