"""Learning curves: eval normalized return vs frames (control steps), one figure per task.

Panels: rows = conditions, columns = frequencies (descending). In each panel, one line
per controller (fixed colour) = mean over its seeds, shaded = min-max across seeds. Seeds
are evaluated at their own frames: each seed is interpolated linearly onto the union of
all seeds' eval frames, within its own first..last evaluation only (never extrapolated),
so past a short (unfinished) seed's last evaluation the mean is over the seeds that
reached it. Dashed: the upper bound, normalized return 1.0. Another learner's controller
(mc@sb3_sac, grid.by_learner) has its controller's colour, dash-dotted.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from muscoord.report import grid
from muscoord.report.collect import Run

COLOURS = {"mc": "tab:red", "mo": "tab:orange", "fi200": "tab:blue", "fi300": "tab:cyan",
           "fi600": "tab:green", "fi900": "tab:purple"}
SPARE = ["tab:brown", "tab:pink", "tab:olive", "tab:gray", "black", "gold"]


def colour(controller: str, others: list[str]) -> str:
    """The fixed colour of a study controller (experiment §4) (of any learner), else the next spare one by `others` order."""
    tag = grid.split_key(controller)[0]
    if tag in COLOURS:
        return COLOURS[tag]
    return SPARE[others.index(controller) % len(SPARE)]


def line_style(controller: str) -> str:
    """Solid for the default learner (TorchRL's SAC), dash-dotted for another (mc@sb3_sac)."""
    return "-" if grid.split_key(controller)[1] == grid.DEFAULT_ALGO else "-."


def hatch(controller: str) -> str | None:
    """No hatch for the default learner's bars, "//" for another's."""
    return None if grid.split_key(controller)[1] == grid.DEFAULT_ALGO else "//"


def seed_band(runs: list[Run]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """(frames, mean, low, high) over the seeds of `runs` that have eval points; None if none."""
    curves = [np.asarray(sorted(r.curve), dtype=float) for r in runs if r.curve]
    if not curves:
        return None
    frames = np.unique(np.concatenate([c[:, 0] for c in curves]))
    values = np.full((len(curves), len(frames)), np.nan)
    for i, c in enumerate(curves):
        inside = (frames >= c[0, 0]) & (frames <= c[-1, 0])
        values[i, inside] = np.interp(frames[inside], c[:, 0], c[:, 1])
    return frames, np.nanmean(values, axis=0), np.nanmin(values, axis=0), np.nanmax(values, axis=0)


def plot_task(runs: list[Run], out: Path) -> list[Path]:
    """Write <out>.png and <out>.pdf for one task's runs; return the paths (none without runs,
    e.g. when every run of the task is corrupt)."""
    if not runs:
        return []
    fig = task_figure(runs)
    paths = [out.with_suffix(".png"), out.with_suffix(".pdf")]
    for p in paths:
        fig.savefig(p, dpi=120)
    return paths


def task_figure(runs: list[Run]):
    """One task's learning curves (a matplotlib Figure): a panel per (condition, frequency),
    a line per controller; `runs` not empty."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure  # no pyplot: no global state, whatever backend is set

    conds, fqs = grid.conditions(runs), grid.freqs(runs)
    ctrls = sorted({r.controller for r in runs}, key=grid.controller_key)
    others = [c for c in ctrls if c not in COLOURS]
    width = 3.2 * len(fqs) + 1
    task = runs[0].task
    title = textwrap.wrap(f"{task}: eval normalized return, mean over seeds, shaded min–max across seeds",
                          width=int(width * 12))  # ~12 characters an inch at 10 pt: one panel's figure is narrow
    extra = 0.17 * (len(title) - 1)  # inches for each further title line
    height = max(2.4 * len(conds), 3.0) + 0.8 + extra  # inches; panels >= 3 in tall: the y label's length
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(conds), len(fqs), sharex=True, sharey=True, squeeze=False)
    for i, obs in enumerate(conds):
        for j, freq in enumerate(fqs):
            ax = axes[i, j]
            for ctrl in ctrls:
                band = seed_band([r for r in runs if (r.freq, r.obs, r.controller) == (freq, obs, ctrl)])
                if band is None:
                    continue
                x, mean, low, high = band
                c = colour(ctrl, others)
                ax.plot(x, mean, color=c, lw=1.5, ls=line_style(ctrl), label=grid.label(ctrl))
                ax.fill_between(x, low, high, color=c, alpha=0.2, lw=0)
            ax.axhline(1.0, color="k", ls="--", lw=1, label="upper bound")
            ax.set_title(f"{freq} Hz · {obs}", fontsize=9)
            ax.grid(alpha=0.3)
            if i == len(conds) - 1:
                ax.set_xlabel("frames (control steps)")
            if j == 0:
                ax.set_ylabel("eval normalized return")
    handles = {}
    for ax in axes.flat:
        for h, name in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(name, h)
    fig.tight_layout(rect=(0, 0, 1, 1 - (0.6 + extra) / height))  # before the title: tight_layout would make room for it twice
    fig.suptitle("\n".join(title), y=1 - 0.1 / height, fontsize=10)
    fig.legend(handles.values(), handles.keys(), loc="upper center", bbox_to_anchor=(0.5, 1 - (0.35 + extra) / height),
               fontsize=8, ncol=len(handles), frameon=False)
    return fig
