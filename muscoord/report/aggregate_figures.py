"""rliable's figures per task: interval estimates and performance profiles, PNG and PDF.

aggregates_<task>.png/.pdf: rows = metrics (normalized return, success rate), columns =
median, IQM, mean, optimality gap (lower is better); per controller a bar spanning the
95% stratified-bootstrap CI, the point estimate marked. profiles_<task>.png/.pdf: per
metric, the fraction of runs (seed x cell) with score > tau vs tau, shaded 95% CI. The
numbers are aggregates.py's over `aggregates.common_cells`; colours are curves.py's (another
learner's controller: its controller's colour, bars hatched, profiles dash-dotted).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from muscoord.report import aggregates, grid
from muscoord.report.curves import COLOURS, colour, hatch, line_style
from muscoord.report.scores import Scores


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure  # no pyplot: no global state, whatever backend is set

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _save(fig, out: Path) -> list[Path]:
    paths = [out.with_suffix(".png"), out.with_suffix(".pdf")]
    for p in paths:
        fig.savefig(p, dpi=120)
    return paths


def _what(s: Scores, metric: str, task: str) -> tuple[list[int], list[str], str]:
    keep, ctrls = aggregates.common_cells(s, metric, task)
    runs = {c: int(np.isfinite(s.scores[metric][c][:, keep]).sum()) for c in ctrls}
    note = f"{len(keep)} cell{'s' * (len(keep) != 1)}; runs " + ", ".join(f"{grid.label(c)} {n}" for c, n in runs.items())
    return keep, ctrls, note


def plot_intervals(table: list[dict], s: Scores, task: str, out: Path) -> list[Path]:
    """Write <out>.png and .pdf: the four aggregates of each metric with 95% CIs, from `table`
    (aggregates.rows(s)); return the paths ([] when no metric has a cell that every controller
    of the task finished)."""
    metrics = [m for m in aggregates.METRICS if aggregates.common_cells(s, m, task)[0]]
    if not metrics:
        return []
    est = {(r["metric"], r["controller"], r["aggregate"]): (r["value"], r["ci_low"], r["ci_high"])
           for r in table if r["task"] == task}
    others = [c for c in s.controllers if c not in COLOURS]
    fig = _figure(2.6 * len(aggregates.AGGREGATES) + 0.6, 0.45 * len(s.controllers) * len(metrics) + 1.4 * len(metrics))
    axes = fig.subplots(len(metrics), len(aggregates.AGGREGATES), squeeze=False)
    for i, metric in enumerate(metrics):
        keep, ctrls, note = _what(s, metric, task)
        for j, name in enumerate(aggregates.AGGREGATES):
            ax = axes[i, j]
            for y, c in enumerate(reversed(ctrls)):
                point, low, high = est[(metric, c, name)]
                ax.barh(y, high - low, left=low, height=0.6, color=colour(c, others), alpha=0.75, hatch=hatch(c))
                ax.vlines(point, y - 0.3, y + 0.3, color="k", lw=1.5)
            ax.set_yticks(range(len(ctrls)), [grid.label(c) for c in reversed(ctrls)] if j == 0 else [])
            ax.set_ylim(-0.6, len(ctrls) - 0.4)
            ax.use_sticky_edges = False  # bars get a margin, not the axes' edge
            ax.margins(x=0.08)
            ax.grid(axis="x", alpha=0.3)
            ax.set_title(aggregates.TITLES[name] + (" (lower is better)" if name == "optimality_gap" else ""),
                         fontsize=9)
            ax.set_xlabel(aggregates.METRICS[metric], fontsize=8)
            ax.tick_params(labelsize=8)
        axes[i, 0].set_ylabel(note, fontsize=7)
    fig.suptitle(f"{task}: aggregate final scores over runs and cells, 95% stratified-bootstrap CIs "
                 f"({aggregates.REPS} resamples); | point estimate", fontsize=9)
    fig.tight_layout()
    return _save(fig, out)


def plot_profiles(s: Scores, task: str, out: Path, reps: int | None = None) -> list[Path]:
    """Write <out>.png and .pdf: performance profiles (fraction of runs with score > tau) of each
    metric with 95% CIs; return the paths ([] as plot_intervals)."""
    metrics = [m for m in aggregates.METRICS if aggregates.common_cells(s, m, task)[0]]
    if not metrics:
        return []
    reps = aggregates.PROFILE_REPS if reps is None else reps
    others = [c for c in s.controllers if c not in COLOURS]
    fig = _figure(4.2 * len(metrics), 3.4)
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    for ax, metric in zip(axes, metrics):
        keep, ctrls, note = _what(s, metric, task)
        for c in ctrls:
            profile, low, high = aggregates.performance_profile(s.scores[metric][c][:, keep], reps=reps)
            ax.plot(aggregates.TAUS, profile, color=colour(c, others), lw=1.5, ls=line_style(c), label=grid.label(c))
            ax.fill_between(aggregates.TAUS, low, high, color=colour(c, others), alpha=0.2, lw=0)
        ax.set_xlabel(f"{aggregates.METRICS[metric]} τ", fontsize=9)
        ax.set_ylabel("fraction of runs with score > τ", fontsize=9)
        ax.set_title(note, fontsize=8)
        ax.set_xlim(0, 1)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, frameon=False)
    fig.suptitle(f"{task}: performance profiles of final scores, shaded 95% stratified-bootstrap CIs "
                 f"({reps} resamples)", fontsize=9)
    fig.tight_layout()
    return _save(fig, out)
