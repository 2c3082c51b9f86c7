"""Write the report folder of a set of runs: build_report(dirs, out) -> Summary.

Files: README.md, runs.csv, tables.md/.tex, success_rate.csv, normalized_return.csv,
statistics.md/.csv, budget.md/.csv, curves_<task>.png/.pdf, scores.npz, marl_eval.json,
aggregates.csv, aggregates_<task>.png/.pdf, profiles_<task>.png/.pdf, missing.md,
mass_sensitivity.md/.png/.pdf where body mass varies, and budgets_at.md/.csv/.png/.pdf where
a finished run has results_at/ evaluations (budgets_at_learners.csv where two learners share
a cell) (see README_TEXT). Everything but
runs.csv, missing.md's run list and the mass page uses the main-body runs (body.py).
Runs of another learner than TorchRL's SAC (algo.name, e.g. sb3_sac) are columns of
their own everywhere but runs.csv (grid.by_learner: mc@sb3_sac, "MC (SB3)"); runs.csv
then gets an `algo` column.
"""

from __future__ import annotations

import csv
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from muscoord.report import (aggregate_figures, aggregates, body, budget, budgets_at, curves, grid, mass, robust,
                             scores, tables)
from muscoord.report.collect import CrashedFolder, Run, scan

IDENTITY = ["task", "freq", "obs", "controller", "seed", "total_frames", "density", "mass_scale"]
RESULT_KEYS = ["episodes", "success_rate", "normalized_return_mean", "normalized_return_std", "return_mean",
               "return_std", "forward_speed_mean", "episode_length_mean", "upper_bound", "wall_time_s",
               "stochastic_success_rate", "stochastic_normalized_return_mean", "stochastic_forward_speed_mean",
               "body_mass_kg"]


class NoRunsError(ValueError):
    """A given folder does not exist or holds no run."""


@dataclass
class Summary:
    out: Path
    runs: int            # run folders found, crashed ones of unknown identity included
    finished: int
    failed: int
    unfinished: int
    missing_cells: int
    crashed: int = 0     # crashed at start (identified or not)
    corrupt: int = 0     # metrics.csv frames repeat or go back

    def line(self) -> str:
        return (f"{self.runs} runs found: {self.finished} finished, {self.failed} failed, "
                f"{self.unfinished} unfinished, {self.crashed} crashed at start, {self.corrupt} corrupt; "
                f"{self.missing_cells} grid points without a run folder")


def collect_all(dirs: list[str | Path]) -> tuple[list[Run], list[CrashedFolder]]:
    """The runs below every folder of `dirs` and the crashed folders of unknown identity;
    NoRunsError naming a folder that is absent or holds neither."""
    runs, unknown = [], []
    for d in map(Path, dirs):
        if not d.is_dir():
            raise NoRunsError(f"{d} does not exist or is not a folder")
        found, crashed = scan(d)
        if not found and not crashed:
            raise NoRunsError(f"{d} holds no training run (no config.yaml of a run below it)")
        runs += found
        unknown += crashed
    unique = {r.path.resolve(): r for r in runs}  # overlapping dirs list a run once
    runs = sorted(unique.values(), key=lambda r: (grid.task_key(r.task), -r.freq, grid.condition_key(r.obs),
                                                  grid.controller_key(r.controller), r.seed, str(r.path)))
    return runs, sorted({c.path.resolve(): c for c in unknown}.values(), key=lambda c: str(c.path))


def collect(dirs: list[str | Path]) -> list[Run]:
    """The runs below every folder of `dirs` (see collect_all)."""
    return collect_all(dirs)[0]


def write_runs_csv(runs: list[Run], path: Path) -> None:
    """runs.csv: one row per run: identity, status, last frame, error, results.json fields; an
    `algo` column after `controller` when a run's learner is not the default (TorchRL's SAC)."""
    terms = sorted({k for r in runs if r.finished for k in r.results if k.startswith("term_")})
    identity = list(IDENTITY)
    if any(r.algo != grid.DEFAULT_ALGO for r in runs):
        identity.insert(identity.index("controller") + 1, "algo")
    fields = identity + ["status", "last_frame", "error", "problem"] + RESULT_KEYS + terms + ["path"]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        for r in runs:
            row = dict(r.results or {})
            row.update({k: getattr(r, k) for k in identity}, status=r.status, last_frame=r.last_frame,
                       error=r.error, problem=r.problem, path=str(r.path))
            writer.writerow({k: ("" if v is None else v) for k, v in row.items()})


README_TEXT = """\
## Files

| file | what it holds |
|---|---|
| `tables.md`, `tables.tex` | per task: success rate (%) and normalized return (mean ± std), rows `freq condition`, columns controllers, best per row in bold, `–` where no run finished (LaTeX needs booktabs) |
| `success_rate.csv`, `normalized_return.csv` | the same numbers unrounded, one row per (task, freq, condition); `<CTRL>_seeds`: finished seeds pooled |
| `statistics.md`, `statistics.csv` | beyond the mean: IQM of the per-seed scores with 95% bootstrap CIs, and P(MC > X) per condition |
| `budget.md`, `budget.csv` | budget-aware comparison per cell: success (%) · forward speed and normalized return at 25 %, 50 %, 100 % of the budget, final stochastic-policy success beside the deterministic one, AUC of the normalized-return curve, frames to 80 % success; mean over seeds [95% bootstrap CI] |
| `mass_sensitivity.md`, `.png`, `.pdf` | only when runs of one (task, freq, condition) differ in body mass: final success (%) and frames to 80 % success vs body mass (kg), one line per controller, mean over seeds, bars min–max |
| `curves_<task>.png`, `.pdf` | learning curves: eval normalized return vs frames, mean over seeds, shaded min–max across seeds |
| `aggregates_<task>.png`, `.pdf`, `aggregates.csv` | rliable's interval estimates of the final normalized return and success rate: median, IQM, mean, optimality gap (γ = 1) over runs and cells (freq, condition), 95% stratified-bootstrap CIs |
| `profiles_<task>.png`, `.pdf` | rliable's performance profiles: fraction of runs (seed × cell) with final score > τ, 95% CIs |
| `scores.npz` | per metric and controller, the final scores [seeds × cells] (NaN: no finished run), with `cells`, `seeds`, `controllers`, `metrics`: rliable's input (see below) |
| `marl_eval.json` | marl-eval's raw-data json: {task: {"<freq>hz_<condition>": {controller: {"seed_<k>": {"step_<i>": {...}, "absolute_metrics": {...}}}}}} |
| `missing.md` | runs not counted as finished (status, last frame, why) and grid points with no run folder |
| `runs.csv` | one row per run folder: identity (with `density`, `mass_scale`), status (see below), last frame, error, problem, results.json fields (`success_rate` a fraction 0..1, as in results.json), path |

## How to read the numbers

- Normalized return = return / U with U = (1 + ẋ_d) · 20 s · ν_c (r_hlty + r_for = 1 + ẋ_d per
  step; 40 ν_c at ẋ_d = 1 m/s): 1.0 is the upper bound. results.json's `upper_bound` is U.
- Status of a run folder: `finished` (results.json), `failed` (train.log has an error),
  `unfinished` (still running or killed), `crashed` (at start: .hydra/, train.log or
  checkpoint.pt but no config.yaml, or config.yaml without a metrics.csv row; a crashed
  folder without .hydra/config.yaml is listed by its path), `corrupt` (metrics.csv frames
  repeat or go back, as two processes on one folder leave them: even with results.json it
  is in no table, statistic or curve). Only finished runs are in the tables.
- A table cell pools all final-evaluation episodes of all finished seeds of the cell. With run i
  evaluated on n_i episodes with mean m_i and std s_i (population std, as results.json):
  mean = Σ n_i m_i / N and std = sqrt(Σ n_i (s_i² + (m_i − mean)²) / N), N = Σ n_i: the mean
  and std of all N episodes together. Success rate = Σ n_i p_i / N in %.
- Bold: the highest value shown in the row (ties: all of them).
- Unfinished, failed, crashed and corrupt runs are in no table or statistic (they are listed in
  `missing.md`); unfinished and failed runs' learning curves are drawn as far as they got.
- Body mass is part of a run's identity (body = task.density × task.mass_scale; mass_scale
  absent in older runs: 1.0). Per task, the tables, statistics, curves, budget page and the
  grid of `missing.md` use only the main body: the body of most of the task's run folders
  (ties: the default of conf/task/<task>.yaml, else the lightest). Runs of other bodies
  (a mass study) are in `mass_sensitivity.md` (with the main body's runs of the same
  freq and condition), in `runs.csv` and in `missing.md`'s list of unfinished runs. Body mass
  in kg: results.json's `body_mass_kg`; runs without it: density × mass_scale × the task's kg
  per unit of it, from the runs that report it (mass ∝ density at a fixed geometry).
- Budget page, per finished seed with budget B = total_frames: at 25 % and 50 %, the last
  evaluation during training at or before 0.25 B (0.5 B) frames (deterministic policy,
  `eval.episodes` episodes; `–` if none was that early); at 100 %, the final evaluation
  of results.json (`eval.final_episodes` episodes), beside it the same evaluation with the
  stochastic policy (`–` in older runs). Every success rate has the mean forward speed (m/s)
  of the same evaluation beside it: success at ~0 m/s is standing, not hopping.
  Frames to 80 %: frames of the first evaluation with `eval_success_rate` ≥ 0.8, never if
  none within B; a cell shows the median over seeds (never counts as more than any budget,
  so it is never when the upper middle seed never got there) and the seeds that reached
  it (in budget.csv: `inf` for never). AUC: trapezoidal integral of `eval_normalized_return`
  over frames from the first to the last evaluation, divided by that span (the curve's mean
  height, normalized-return units; one evaluation: its value). A cell: mean over seeds
  (frames: median) with a 95% percentile bootstrap CI over seeds where ≥ 2 seeds have it.
- scores.npz: key `<metric>/<controller>` ([seeds × cells], row i = seed `seeds[i]`, column j =
  cell `cells[j]` = "<task>/<freq>hz/<condition>", in table order); metrics success_rate
  (a fraction 0..1), normalized_return, return, forward_speed, episode_length and, where
  runs have them, stochastic_success_rate / _normalized_return / _forward_speed.
  `muscoord.report.scores.load(path).complete(metric)` gives rliable's {controller:
  [runs × cells]} without NaN (cells every controller finished, seeds finished in all of them).
- rliable figures (aggregates_, profiles_): per task, over the cells where every
  controller has a finished run (the figure names the cells and runs); median and mean:
  of the per-cell means over seeds; IQM and optimality gap: over all runs' scores; CIs:
  each cell's seeds resampled on their own, percentile intervals (numpy, held to rliable
  by tests/test_scores.py).
- marl_eval.json: steps are the evaluations during training (metrics.csv, one value each:
  that evaluation's mean), absolute_metrics the final evaluation per episode (episodes.csv;
  runs without one: the single mean of results.json).
"""


def learner_lines(runs: list[Run]) -> list[str]:
    """README's "Learners" section, when a run was trained by another learner than TorchRL's SAC."""
    algos = grid.learners(runs)
    if algos == [grid.DEFAULT_ALGO] or not algos:
        return []
    count = Counter(r.algo for r in runs)
    named = ", ".join(f"`{a}` ({count[a]} runs" + (", bare controller names: MC, FI300, ..." if a == grid.DEFAULT_ALGO
                      else f", columns `<CONTROLLER> ({grid.algo_label(a)})`, keys `<controller>@{a}`") + ")"
                      for a in algos)
    return ["## Learners", "",
            f"- Runs of {len(algos)} learners (config.yaml's `algo.name`; none: `sac`, TorchRL's SAC): {named}. "
            "Every table, statistic, budget row, curve, aggregate figure, `scores.npz` key "
            "(`<metric>/<controller>@<algo>`) and `marl_eval.json` algorithm keeps them apart; "
            "P(MC > X) compares controllers of one learner; `runs.csv` has an `algo` column.", ""]


def readme(runs: list[Run], summary: Summary, dirs, main: list[Run] | None = None,
           unknown: list[CrashedFolder] = (), interim: bool = False,
           margins: budgets_at.Margins = budgets_at.Margins()) -> str:
    """README.md; the budgets_at rows and section only where budgets_at.md is written (main-body runs)."""
    main = runs if main is None else main
    lines = ["# Report", "", f"Runs collected below: {', '.join(f'`{d}`' for d in dirs)}", "",
             f"**{summary.line()}.**", ""]
    notes = body.note_lines(runs)
    if notes:
        lines += ["## Bodies", ""] + [f"- {n}" for n in notes] + [""]
    lines += learner_lines(runs)
    at_frames = budgets_at.readme_lines(main, interim, margins)
    lines += at_frames
    open_runs = [r for r in runs if not r.finished]
    gaps = grid.missing_cells(main)
    if open_runs or gaps or unknown or grid.warning_lines(runs):
        lines += ["## Missing (details in `missing.md`)", ""]
        for r in open_runs[:20]:
            lines.append(f"- {r.status}: {r.task} {r.freq} Hz {r.obs} {grid.label(r.controller)} seed {r.seed}, "
                         f"last frame {r.last_frame if r.last_frame is not None else 'none'}"
                         + (f": {r.problem}" if r.problem else ""))
        for c in unknown[:20]:
            lines.append(f"- crashed: `{c.path}`: {c.reason}")
        if len(unknown) > 20:
            lines.append(f"- … and {len(unknown) - 20} more crashed folders")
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
    text = README_TEXT
    if at_frames:
        row = next(line for line in text.splitlines() if line.startswith("| `budget.md`"))
        text = text.replace(row, row + "\n" + budgets_at.README_ROW)
    return "\n".join(lines) + "\n" + text


def build_report(dirs: list[str | Path], out: str | Path | None = None, interim: bool = False,
                 margins: budgets_at.Margins = budgets_at.Margins()) -> Summary:
    """Collect the runs below `dirs` and write the report into `out` (default <dirs[0]>/report).
    `interim`: the budgets_at page counts unfinished runs' results_at/ evaluations too; every
    other table, statistic and figure counts finished runs only, as without it. `margins`: how
    small a change between the last two budgets counts as none (budgets_at's settled flag)."""
    runs, unknown = collect_all(dirs)
    out = Path(out) if out is not None else Path(dirs[0]) / "report"
    out.mkdir(parents=True, exist_ok=True)
    write_runs_csv(runs, out / "runs.csv")
    runs = grid.by_learner(runs)  # from here on a learner other than TorchRL's SAC has columns of its own
    main = body.main_runs(runs)
    summary = Summary(out=out, runs=len(runs) + len(unknown), finished=sum(r.finished for r in runs),
                      failed=sum(r.status == "failed" for r in runs),
                      unfinished=sum(r.status == "unfinished" for r in runs),
                      missing_cells=len(grid.missing_cells(main)),
                      crashed=sum(r.status == "crashed" for r in runs) + len(unknown),
                      corrupt=sum(r.status == "corrupt" for r in runs))
    (out / "tables.md").write_text(tables.markdown(main))
    (out / "tables.tex").write_text(tables.latex(main))
    tables.write_csv(main, out)
    stat_rows = robust.rows(main)
    robust.write_csv(stat_rows, out / "statistics.csv")
    (out / "statistics.md").write_text(robust.markdown(stat_rows))
    (out / "budget.md").write_text(budget.markdown(main))
    budget.write_csv(main, out / "budget.csv")
    budgets_at.write(main, out, interim, margins)
    for task in grid.tasks(main):  # a corrupt run's frames are out of order: no curve of it
        curves.plot_task([r for r in main if r.task == task and r.corrupt is None], out / f"curves_{task}")
    mass.write(runs, out)
    final_scores = scores.collect_scores(main)
    scores.write_npz(final_scores, out / "scores.npz")
    scores.write_marl_eval(main, out / "marl_eval.json")
    aggregate_rows = aggregates.rows(final_scores)
    aggregates.write_csv(aggregate_rows, out / "aggregates.csv")
    for task in grid.tasks(main):
        aggregate_figures.plot_intervals(aggregate_rows, final_scores, task, out / f"aggregates_{task}")
        aggregate_figures.plot_profiles(final_scores, task, out / f"profiles_{task}")
    (out / "missing.md").write_text(grid.missing_markdown(runs, main, unknown))
    (out / "README.md").write_text(readme(runs, summary, dirs, main, unknown, interim, margins))
    return summary
