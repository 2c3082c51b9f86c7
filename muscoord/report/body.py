"""Which body the main tables show, and each run's body mass in kg.

A run's body is its effective density `Run.body` = task.density x task.mass_scale.
The main body of a task is the body of most of its run folders (ties: the default of
conf/task/<task>.yaml if it is among them, else the lightest); tables, statistics,
curves, budget and the grid in missing.md use only runs of the main body, and
mass_sensitivity.md covers every body. Body mass in kg: results.json's body_mass_kg;
for a run without it (older or unfinished), body x the task's kg per unit of body
(the median of body_mass_kg / body over the task's runs that report it: mass is
proportional to density x mass_scale at a fixed geometry); None when no run of the
task reports body_mass_kg.
"""

from __future__ import annotations

import statistics
from collections import Counter

from muscoord.config import load_group
from muscoord.report import grid
from muscoord.report.collect import Run


def default_body(task: str) -> float | None:
    """density x mass_scale of conf/task/<task>.yaml, None when it cannot be read."""
    try:
        cfg = load_group("task", task)
        return round(float(cfg.density) * float(cfg.get("mass_scale", 1.0) or 1.0), 6)
    except Exception:  # no conf/ beside the package, unknown task, no density: no default
        return None


def main_bodies(runs: list[Run]) -> dict[str, float | None]:
    """{task: its main body}: the body of most run folders; ties: the conf default, else the lightest."""
    out = {}
    for task in grid.tasks(runs):
        count = Counter(r.body for r in runs if r.task == task)
        top = max(count.values())
        tied = [b for b, n in count.items() if n == top]
        default = default_body(task)
        out[task] = default if default in tied else min(tied, key=lambda b: (b is None, b or 0.0))
    return out


def main_runs(runs: list[Run]) -> list[Run]:
    """The runs of each task's main body."""
    main = main_bodies(runs)
    return [r for r in runs if r.body == main[r.task]]


def kg_per_body(runs: list[Run]) -> dict[str, float]:
    """{task: median body_mass_kg / body} over the runs that report both; tasks without any left out."""
    ratios = {}
    for r in runs:
        if r.body_mass_kg is not None and r.body:
            ratios.setdefault(r.task, []).append(r.body_mass_kg / r.body)
    return {task: statistics.median(x) for task, x in ratios.items()}


def mass_kg(run: Run, per_body: dict[str, float]) -> float | None:
    """The run's body mass: body_mass_kg, else body x the task's kg per body, else None."""
    if run.body_mass_kg is not None:
        return run.body_mass_kg
    if run.body is None or run.task not in per_body:
        return None
    return run.body * per_body[run.task]


def fmt_body(body: float | None) -> str:
    return "?" if body is None else f"{body:g} kg/m³"


def note_lines(runs: list[Run]) -> list[str]:
    """README lines naming the main body of every task with runs of more than one body."""
    main, out = main_bodies(runs), []
    for task in grid.tasks(runs):
        mine = [r for r in runs if r.task == task]
        others = Counter(r.body for r in mine if r.body != main[task])
        if others:
            rest = ", ".join(f"{fmt_body(b)} ({n} runs)" for b, n in sorted(others.items(), key=lambda x: x[0] or 0.0))
            out.append(f"{task}: runs of {len(others) + 1} bodies; the tables, statistics, curves and budget "
                       f"use the main body, density x mass_scale = {fmt_body(main[task])} "
                       f"({len(mine) - sum(others.values())} runs); the others, {rest}, are in "
                       "mass_sensitivity.md")
    return out
