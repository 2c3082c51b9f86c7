"""Write the report folder of a set of runs: build_report(dirs, out) -> Summary.

Files: README.md, runs.csv, tables.md/.tex, success_rate.csv, normalized_return.csv,
statistics.md/.csv, curves_<task>.png/.pdf, missing.md (see README_TEXT).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from muscoord.report import curves, grid, robust, tables
from muscoord.report.collect import Run, find_runs

IDENTITY = ["task", "freq", "obs", "controller", "seed", "total_frames"]
RESULT_KEYS = ["episodes", "success_rate", "normalized_return_mean", "normalized_return_std", "return_mean",
               "return_std", "forward_speed_mean", "episode_length_mean", "upper_bound", "wall_time_s"]


class NoRunsError(ValueError):
    """A given folder does not exist or holds no run."""


@dataclass
class Summary:
    out: Path
    runs: int
    finished: int
    failed: int
    unfinished: int
    missing_cells: int

    def line(self) -> str:
        return (f"{self.runs} runs found: {self.finished} finished, {self.failed} failed, "
                f"{self.unfinished} unfinished; {self.missing_cells} grid points without a run folder")


def collect(dirs: list[str | Path]) -> list[Run]:
    """The runs below every folder of `dirs`; NoRunsError naming a folder that is absent or empty."""
    runs = []
    for d in map(Path, dirs):
        if not d.is_dir():
            raise NoRunsError(f"{d} does not exist or is not a folder")
        found = find_runs(d)
        if not found:
            raise NoRunsError(f"{d} holds no training run (no config.yaml of a run below it)")
        runs += found
    unique = {r.path.resolve(): r for r in runs}  # overlapping dirs list a run once
    return sorted(unique.values(), key=lambda r: (grid.task_key(r.task), -r.freq, grid.condition_key(r.obs),
                                                  grid.controller_key(r.controller), r.seed, str(r.path)))


def write_runs_csv(runs: list[Run], path: Path) -> None:
    """runs.csv: one row per run: identity, status, last frame, error, results.json fields."""
    terms = sorted({k for r in runs if r.finished for k in r.results if k.startswith("term_")})
    fields = IDENTITY + ["status", "last_frame", "error"] + RESULT_KEYS + terms + ["path"]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        for r in runs:
            row = dict(r.results or {})
            row.update({k: getattr(r, k) for k in IDENTITY}, status=r.status, last_frame=r.last_frame,
                       error=r.error, path=str(r.path))
            writer.writerow({k: ("" if v is None else v) for k, v in row.items()})


README_TEXT = """\
## Files

| file | what it holds |
|---|---|
| `tables.md`, `tables.tex` | per task: success rate (%) and normalized return (mean ± std), rows `freq condition`, columns controllers, best per row in bold, `–` where no run finished (LaTeX needs booktabs) |
| `success_rate.csv`, `normalized_return.csv` | the same numbers unrounded, one row per (task, freq, condition); `<CTRL>_seeds`: finished seeds pooled |
| `statistics.md`, `statistics.csv` | beyond the mean: IQM of the per-seed scores with 95% bootstrap CIs, and P(MC > X) per condition |
| `curves_<task>.png`, `.pdf` | learning curves: eval normalized return vs frames, mean over seeds, shaded min–max across seeds |
| `missing.md` | runs without results.json (last frame, error) and grid points with no run folder |
| `runs.csv` | one row per run folder: identity, status (finished / failed / unfinished), last frame, results.json fields (`success_rate` a fraction 0..1, as in results.json), path |

## How to read the numbers

- Normalized return = return / U with U = 40 ν_c (2 per step × 20 s): 1.0 is the upper bound.
- A table cell pools all final-evaluation episodes of all finished seeds of the cell. With run i
  evaluated on n_i episodes with mean m_i and std s_i (population std, as results.json):
  mean = Σ n_i m_i / N and std = sqrt(Σ n_i (s_i² + (m_i − mean)²) / N), N = Σ n_i: the mean
  and std of all N episodes together. Success rate = Σ n_i p_i / N in %.
- Bold: the highest value shown in the row (ties: all of them).
- Unfinished and failed runs are in no table or statistic (they are listed in `missing.md`);
  their learning curves are drawn as far as they got.
"""


def readme(runs: list[Run], summary: Summary, dirs) -> str:
    lines = ["# Report", "", f"Runs collected below: {', '.join(f'`{d}`' for d in dirs)}", "",
             f"**{summary.line()}.**", ""]
    open_runs = [r for r in runs if not r.finished]
    gaps = grid.missing_cells(runs)
    if open_runs or gaps or grid.warning_lines(runs):
        lines += ["## Missing (details in `missing.md`)", ""]
        for r in open_runs[:20]:
            lines.append(f"- {r.status}: {r.task} {r.freq} Hz {r.obs} {grid.label(r.controller)} seed {r.seed}, "
                         f"last frame {r.last_frame if r.last_frame is not None else 'none'}"
                         + (f": {r.error}" if r.error else ""))
        if len(open_runs) > 20:
            lines.append(f"- … and {len(open_runs) - 20} more runs without results.json")
        for t, f, o, c, s in gaps[:20]:
            lines.append(f"- no run folder: {t} {f} Hz {o} {grid.label(c)} seed {s}")
        if len(gaps) > 20:
            lines.append(f"- … and {len(gaps) - 20} more grid points without a run folder")
        lines += [f"- warning: {w}" for w in grid.warning_lines(runs)]
        lines.append("")
    else:
        lines += ["Every run found is finished and the inferred grid is complete.", ""]
    return "\n".join(lines) + README_TEXT


def build_report(dirs: list[str | Path], out: str | Path | None = None) -> Summary:
    """Collect the runs below `dirs` and write the report into `out` (default <dirs[0]>/report)."""
    runs = collect(dirs)
    out = Path(out) if out is not None else Path(dirs[0]) / "report"
    out.mkdir(parents=True, exist_ok=True)
    summary = Summary(out=out, runs=len(runs), finished=sum(r.finished for r in runs),
                      failed=sum(r.status == "failed" for r in runs),
                      unfinished=sum(r.status == "unfinished" for r in runs),
                      missing_cells=len(grid.missing_cells(runs)))
    write_runs_csv(runs, out / "runs.csv")
    (out / "tables.md").write_text(tables.markdown(runs))
    (out / "tables.tex").write_text(tables.latex(runs))
    tables.write_csv(runs, out)
    stat_rows = robust.rows(runs)
    robust.write_csv(stat_rows, out / "statistics.csv")
    (out / "statistics.md").write_text(robust.markdown(stat_rows))
    for task in grid.tasks(runs):
        curves.plot_task([r for r in runs if r.task == task], out / f"curves_{task}")
    (out / "missing.md").write_text(grid.missing_markdown(runs))
    (out / "README.md").write_text(readme(runs, summary, dirs))
    return summary
