"""List an experiment grid's jobs and how far each got, without running anything.

    python -m runners.grid experiment=monoped_grid            # 600 jobs, one line each
    python -m runners.grid experiment=biped_grid --summary    # counts only

Each line: status (done | partial <frames> | pending), the run folder, the overrides.
The jobs are those `python -m runners.train -m experiment=<name>` launches (Hydra's
basic sweeper expansion of the experiment's hydra.sweeper.params).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from muscoord.config import ConfigError
from muscoord.grid import experiments, grid_jobs, job_folders


def status(folder: Path) -> str:
    if (folder / "results.json").exists():
        return "done"
    metrics = folder / "metrics.csv"
    if metrics.exists():
        with metrics.open() as f:
            rows = list(csv.DictReader(f))
        return f"partial {rows[-1]['frames'] if rows else 0}"
    return "pending"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m runners.grid", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("experiment", help="experiment=<name>: " + ", ".join(experiments()))
    parser.add_argument("overrides", nargs="*", help="extra overrides, as for runners.train")
    parser.add_argument("--summary", action="store_true", help="print only the counts")
    args = parser.parse_args(argv)
    name = args.experiment.removeprefix("experiment=")
    try:
        jobs = grid_jobs(name, args.overrides)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    counts = {"done": 0, "partial": 0, "pending": 0}
    folders = job_folders(name, [[*args.overrides, *job] for job in jobs])
    for job, folder in zip(jobs, folders):
        state = status(folder)
        counts[state.split()[0]] += 1
        if not args.summary:
            print(f"{state:<14} {folder}  {' '.join(job)}")
    print(f"{name}: {len(jobs)} jobs: {counts['done']} done, {counts['partial']} partial, "
          f"{counts['pending']} pending")


if __name__ == "__main__":
    main()
