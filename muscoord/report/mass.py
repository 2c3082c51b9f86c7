"""Body-mass sensitivity -> mass_sensitivity.md/.png/.pdf, only where body mass varies.

A (task, freq, condition) gets a row of two panels when its finished runs have more than
one body (density x mass_scale): final success rate (%, results.json) vs body mass and
frames to 80 % success (budget.frames_to_threshold) vs body mass, one line per controller:
mean over seeds, bars min–max across seeds. Frames to 80 % averages the seeds that reached
it (k/n beside a point when not all did); a body where no seed did is an x on the budget
line. Body mass in kg as in body.py (results.json's body_mass_kg, else scaled from a run
that reports it); a task where no run reports it is plotted against density x mass_scale.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from muscoord.report import body, budget, grid
from muscoord.report.collect import Run
from muscoord.report.curves import COLOURS, colour

FILES = ("mass_sensitivity.md", "mass_sensitivity.png", "mass_sensitivity.pdf")


def groups(runs: list[Run]) -> dict[tuple, list[Run]]:
    """{(task, freq, obs): its finished runs} for those whose finished runs have more than one body."""
    by = {}
    for r in runs:
        if r.finished:
            by.setdefault((r.task, r.freq, r.obs), []).append(r)
    order = sorted(by, key=lambda g: (grid.task_key(g[0]), -g[1], grid.condition_key(g[2])))
    return {g: by[g] for g in order if len({r.body for r in by[g]}) > 1}


def points(runs: list[Run], per_body: dict[str, float]) -> list[dict]:
    """One dict per (controller, body) of a group: x, seeds, success and frames-to-80 per seed."""
    by = {}
    for r in runs:
        by.setdefault((r.controller, r.body), []).append(r)
    out = []
    for (ctrl, b), mine in sorted(by.items(), key=lambda x: (grid.controller_key(x[0][0]), x[0][1] or 0.0)):
        kg = [body.mass_kg(r, per_body) for r in mine]
        values = [budget.seed_values(r) for r in mine]
        out.append(dict(controller=ctrl, body=b, kg=None if None in kg else float(np.mean(kg)), seeds=len(mine),
                        success=[v["success_100"] for v in values if v["success_100"] is not None],
                        speed=[v["forward_speed_100"] for v in values if v["forward_speed_100"] is not None],
                        frames=[v["frames_to_80"] for v in values if v["frames_to_80"] is not None],
                        budget=max((budget.budget_of(r) or 0) for r in mine)))
    return out


def _x(p: dict, in_kg: bool) -> float:
    return p["kg"] if in_kg else (p["body"] or 0.0)


def plot(table: dict[tuple, list[dict]], in_kg: dict[str, bool], out: Path) -> list[Path]:
    """Write <out>.png and .pdf: a row per group, panels success and frames to 80 % vs mass."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 2.8 * len(table) + 0.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(table), 2, squeeze=False)
    ctrls = sorted({p["controller"] for pts in table.values() for p in pts}, key=grid.controller_key)
    others = [c for c in ctrls if c not in COLOURS]
    for i, ((task, freq, obs), pts) in enumerate(table.items()):
        left, right = axes[i]
        kg = in_kg[task]
        top = max(p["budget"] for p in pts)
        for ctrl in ctrls:
            mine = sorted((p for p in pts if p["controller"] == ctrl), key=lambda p: _x(p, kg))
            if not mine:
                continue
            c = colour(ctrl, others)
            got = [p for p in mine if p["success"]]
            x = [_x(p, kg) for p in got]
            mean = np.array([np.mean(p["success"]) for p in got])
            err = [mean - [min(p["success"]) for p in got], [max(p["success"]) for p in got] - mean]
            left.errorbar(x, mean, yerr=err, color=c, marker="o", ms=4, capsize=3, lw=1.5, label=grid.label(ctrl))
            reached = [p for p in mine if any(math.isfinite(f) for f in p["frames"])]
            fin = [[f for f in p["frames"] if math.isfinite(f)] for p in reached]
            x = [_x(p, kg) for p in reached]
            mean = np.array([np.mean(f) for f in fin])
            err = [mean - [min(f) for f in fin], [max(f) for f in fin] - mean]
            right.errorbar(x, mean, yerr=err, color=c, marker="o", ms=4, capsize=3, lw=1.5)
            for p, xi, yi, f in zip(reached, x, mean, fin):
                if len(f) < len(p["frames"]):
                    right.annotate(f"{len(f)}/{len(p['frames'])}", (xi, yi), textcoords="offset points",
                                   xytext=(4, 4), fontsize=7, color=c)
            never = [p for p in mine if p["frames"] and not any(math.isfinite(f) for f in p["frames"])]
            if never:
                right.plot([_x(p, kg) for p in never], [top] * len(never), "x", color=c, ms=7)
        right.axhline(top, color="k", ls=":", lw=1)
        right.annotate("budget (x: never)", (0.01, top), xycoords=("axes fraction", "data"),
                       textcoords="offset points", xytext=(0, 3), fontsize=7)
        xlabel = "body mass (kg)" if kg else "density × mass_scale (kg/m³)"
        for ax, ylabel in ((left, "final success rate (%)"), (right, "frames to 80 % success")):
            ax.set_title(f"{task} · {freq} Hz · {obs}", fontsize=9)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
        left.set_ylim(-5, 105)
        right.set_ylim(0, top * 1.1)
    handles = {}
    for ax in axes[:, 0]:
        for h, name in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(name, h)
    height = fig.get_size_inches()[1]
    fig.suptitle("body-mass sensitivity: mean over seeds, bars min–max across seeds", y=1 - 0.1 / height,
                 fontsize=10)
    fig.legend(handles.values(), handles.keys(), loc="upper center", bbox_to_anchor=(0.5, 1 - 0.3 / height),
               fontsize=8, ncol=max(len(handles), 1), frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.55 / height))
    paths = [out.with_suffix(".png"), out.with_suffix(".pdf")]
    for p in paths:
        fig.savefig(p, dpi=120)
    return paths


def _range(x: list[float], digits: int) -> str:
    if not x:
        return "–"
    text = f"{np.mean(x):.{digits}f}"
    return text if len(x) < 2 else f"{text} [{min(x):.{digits}f}, {max(x):.{digits}f}]"


def _frames(f: list[float]) -> str:
    if not f:
        return "–"
    return f"{budget._fmt(float(np.median(f)), 0)} ({sum(math.isfinite(v) for v in f)}/{len(f)})"


def markdown(table: dict[tuple, list[dict]], main: dict[str, float | None]) -> str:
    lines = ["# Body-mass sensitivity", "",
             "Runs of one (task, freq, condition) with different bodies (density x mass_scale). "
             "Body mass: results.json's body_mass_kg, else density x mass_scale times the task's kg per "
             "unit of it from runs that report body_mass_kg (\"?\" when none does). Final success: results.json "
             "(deterministic policy), mean [min, max] over seeds · mean forward speed. Frames to 80 %: "
             "first evaluation during training with success >= 80 %, median over seeds (never counts as "
             "more than any budget) and seeds that reached it. Main: the body the other tables use.", "",
             "![body-mass sensitivity](mass_sensitivity.png)", ""]
    for (task, freq, obs), pts in table.items():
        lines += [f"## {task} {freq} Hz {obs}", "",
                  "| controller | density x mass_scale (kg/m³) | body mass (kg) | seeds | final success % · speed "
                  "| frames to 80 % (reached) |", "|---|---|---|---|---|---|"]
        for p in pts:
            mark = " (main)" if p["body"] == main.get(task) else ""
            kg = "?" if p["kg"] is None else f"{p['kg']:.2f}"
            speed = f"{np.mean(p['speed']):.2f} m/s" if p["speed"] else "–"
            rho = "?" if p["body"] is None else f"{p['body']:g}"
            lines.append(f"| {grid.label(p['controller'])} | {rho}{mark} | {kg} | {p['seeds']} "
                         f"| {_range(p['success'], 1)} · {speed} | {_frames(p['frames'])} |")
        lines.append("")
    return "\n".join(lines)


def write(runs: list[Run], folder: Path) -> list[Path]:
    """Write the page and figure when some group varies in body mass; else remove stale ones. Paths written."""
    found = groups(runs)
    if not found:
        for name in FILES:
            (folder / name).unlink(missing_ok=True)
        return []
    per_body = body.kg_per_body(runs)
    table = {g: points(rs, per_body) for g, rs in found.items()}
    in_kg = {t: all(p["kg"] is not None for (task, _, _), pts in table.items() if task == t for p in pts)
             for t in {g[0] for g in table}}
    paths = plot(table, in_kg, folder / "mass_sensitivity")
    (folder / FILES[0]).write_text(markdown(table, body.main_bodies(runs)))
    return [folder / FILES[0]] + paths
