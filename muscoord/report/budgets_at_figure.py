"""The figure of budgets_at.md (budgets_at.py) -> budgets_at.png/.pdf.

Per cell (task, freq, condition) two panels, success rate (%) above normalized return, against
frames at the budgets of results_at/; one line per controller (curves.py's colours; another
learner's controller dash-dotted) = mean over seeds, markers at the budgets, band = 95 %
bootstrap CI over seeds (none at a budget with one seed); an open marker where fewer seeds
have the budget than the controller has elsewhere. Cells in rows of four; frames on a log
axis when the budgets span a factor >= 4 (eval.at_frames often doubles).
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from muscoord.report import grid
from muscoord.report.curves import COLOURS, colour, line_style


def frames_label(x: float) -> str:
    """25000 -> 25k, 1500000 -> 1.5M."""
    for unit, size in (("M", 1e6), ("k", 1e3)):
        if abs(x) >= size:
            return f"{x / size:g}{unit}"
    return f"{x:g}"


def plot(table: dict, out: Path, columns: int = 4) -> list[Path]:
    """<out>.png and .pdf of `table` ({(task, freq, obs, controller): budgets_at.Series}): per cell two
    panels (success, normalized return) against frames, a line per controller (mean over seeds, markers
    at the budgets, open where fewer seeds have it) with its 95 % CI band; cells in rows of `columns`;
    frames on a log axis when the largest budget is >= 4 x the smallest. The paths written."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter, NullLocator

    cells = list(dict.fromkeys(k[:3] for k in table))
    ncols = min(columns, len(cells))
    nrows = -(-len(cells) // ncols)
    every = sorted({b for s in table.values() for b in s.budgets})
    log = every[-1] >= 4 * every[0]
    fig = Figure(figsize=(max(3.6 * ncols + 0.4, 7.0), 4.4 * nrows + 0.9), layout="constrained")
    FigureCanvasAgg(fig)
    spec = fig.add_gridspec(3 * nrows - 1, ncols, height_ratios=([1, 1, 0.12] * nrows)[:-1])
    ctrls = sorted({k[3] for k in table}, key=grid.controller_key)
    others = [c for c in ctrls if grid.split_key(c)[0] not in COLOURS]
    for i, cell in enumerate(cells):
        row, col = 3 * (i // ncols), i % ncols
        top = fig.add_subplot(spec[row, col])
        bottom = fig.add_subplot(spec[row + 1, col], sharex=top)
        budgets = set()
        for ctrl in ctrls:
            s = table.get(cell + (ctrl,))
            if s is None:
                continue
            budgets |= set(s.budgets)
            c, most = colour(ctrl, others), max(s.seeds(b) for b in s.budgets)
            for ax, m in ((top, "success"), (bottom, "normalized_return")):
                pts = [p for p in ((b, s.stat(b, m)) for b in s.budgets) if p[1] is not None]
                if not pts:
                    continue
                x = np.array([b for b, _ in pts], dtype=float)
                mean = np.array([p.value for _, p in pts])
                low = np.array([np.nan if p.low is None else p.low for _, p in pts])
                high = np.array([np.nan if p.high is None else p.high for _, p in pts])
                ax.plot(x, mean, color=c, ls=line_style(ctrl), lw=1.5, label=grid.label(ctrl))
                full = np.array([p.n >= most for _, p in pts])
                ax.plot(x[full], mean[full], "o", color=c, ms=4)
                ax.plot(x[~full], mean[~full], "o", color=c, ms=4.5, mfc="white", mew=1.2)
                ax.fill_between(x, low, high, color=c, alpha=0.15, lw=0)
        task, freq, obs = cell
        top.set_title(f"{task} · {freq} Hz · {obs}", fontsize=9)
        top.set_ylim(-5, 105)
        top.tick_params(labelbottom=False)
        if log:
            top.set_xscale("log", base=2)
        top.set_xticks(sorted(budgets))
        top.xaxis.set_major_formatter(FuncFormatter(lambda v, _: frames_label(v)))
        top.xaxis.set_minor_locator(NullLocator())
        for ax in (top, bottom):
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
        bottom.set_xlabel("frames (budget" + (", log scale)" if log else ")"), fontsize=8)
        if col == 0:
            top.set_ylabel("success (%)", fontsize=8)
            bottom.set_ylabel("normalized return", fontsize=8)
    handles = {}
    for ax in fig.axes:
        for h, name in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(name, h)
    # the title is the legend's: constrained layout sets a suptitle and an outside legend on top of each other
    legend = fig.legend(handles.values(), handles.keys(), loc="outside upper center", fontsize=8,
               ncol=min(len(handles), 8), frameon=False, title_fontsize=9, alignment="center",
               title=textwrap.fill("full evaluations at budgets (results_at/): mean over seeds, band 95 % "
                                   "bootstrap CI over seeds, open marker: fewer seeds at that budget",
                                   width=int(13 * fig.get_size_inches()[0])))  # ~13 characters of 9 pt an inch
    legend.get_title().set_multialignment("center")
    paths = [out.with_suffix(".png"), out.with_suffix(".pdf")]
    for p in paths:
        fig.savefig(p, dpi=120)
    return paths
