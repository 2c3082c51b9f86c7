"""The report of a sweep: `python -m runners.report <dirs> [--out DIR]`.

    from muscoord.report import build_report
    summary = build_report(["outputs/sweeps"])      # writes outputs/sweeps/report/
    print(summary.out, summary.line())

Modules, one idea each: collect (find and load run folders), grid (row/column order,
missing grid points, missing.md), tables (pooled mean ± std and success tables),
stats (IQM, bootstrap CIs, probability of improvement), robust (those per cell ->
statistics.md/.csv), budget (success, return, speed at budget fractions, AUC, frames to
80 % success -> budget.md/.csv), budgets_at (the full evaluations at budgets of
results_at/, settled flags, learners compared -> budgets_at.md/.csv, budgets_at_figure: its
figure), body (the main body of a task, body mass in kg), mass (body-mass sensitivity
page), curves (learning-curve figures), scores (final scores per
run -> scores.npz for rliable, marl_eval.json), aggregates (rliable's median, IQM, mean,
optimality gap and performance profiles with stratified-bootstrap CIs -> aggregates.csv),
aggregate_figures (their figures), build (the report folder).
"""

from muscoord.report.build import NoRunsError, Summary, build_report
from muscoord.report.collect import CrashedFolder, Run, find_runs, scan

__all__ = ["CrashedFolder", "NoRunsError", "Run", "Summary", "build_report", "find_runs", "scan"]
