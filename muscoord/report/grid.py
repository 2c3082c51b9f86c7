"""The experiment grid: the order of rows and columns, and what a partial grid lacks.

Rows are (freq, condition): frequency descending, then conditions in experiment §5 order
(nominal, delayed, partial, delayed_partial, substituted; others after, by name).
Columns are controllers: MC MO FI200 FI300 FI600 FI900, then any other seen (FI<k> by k).
The inferred grid of a task is the product of the controllers, frequencies, conditions
and seeds seen in it; `missing_cells` lists the points of it with no run folder.

The learner (`Run.algo`, config.yaml's algo.name) is an axis too: `by_learner` gives a run
of any learner but the default (TorchRL's SAC, algo=sac) the column key
`<controller>@<algo>` (mc@sb3_sac, label "MC (SB3)"), so every table, statistic, score
and figure keeps the learners apart; runs of algo=sac keep the bare tag, and a report of
TorchRL runs alone is what it was before the axis existed. Columns: the six controllers
of each learner seen (the default's first), then any other.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
from collections import Counter

from muscoord.report.collect import Run

CONDITIONS = ("nominal", "delayed", "partial", "delayed_partial", "substituted")
CONTROLLERS = ("mc", "mo", "fi200", "fi300", "fi600", "fi900")
TASKS = ("monoped", "biped")
DEFAULT_ALGO = "sac"                 # TorchRL's SAC (conf/algo/sac.yaml, no algo.name): bare controller tags
ALGO_LABELS = {"sac": "SAC", "sb3_sac": "SB3"}
SEP = "@"


def learner_key(controller: str, algo: str = DEFAULT_ALGO) -> str:
    """The column key of a controller trained by a learner: the tag for the default learner, else tag@algo."""
    return controller if algo == DEFAULT_ALGO else f"{controller}{SEP}{algo}"


def split_key(key: str) -> tuple[str, str]:
    """(controller tag, algo) of a column key (learner_key's inverse)."""
    tag, _, algo = key.partition(SEP)
    return tag, (algo or DEFAULT_ALGO)


def learners(runs: list[Run]) -> list[str]:
    """The learners (algo names) of the runs, the default first, then by name."""
    return sorted({r.algo for r in runs}, key=lambda a: (a != DEFAULT_ALGO, a))


def by_learner(runs: list[Run]) -> list[Run]:
    """The runs with the controller of every run of another learner than the default keyed by it
    (mc -> mc@sb3_sac); runs of the default learner are returned as they are."""
    return [r if r.algo == DEFAULT_ALGO else dataclasses.replace(r, controller=learner_key(r.controller, r.algo))
            for r in runs]


def algo_label(algo: str) -> str:
    return ALGO_LABELS.get(algo, algo.upper())


def controller_key(tag: str) -> tuple:
    """Order of columns: learner (the default first, then by name), then controller (experiment §4 order, FI<k> by k)."""
    tag, algo = split_key(tag)
    learner = (0, "") if algo == DEFAULT_ALGO else (1, algo)
    if tag in CONTROLLERS:
        return learner + (0, CONTROLLERS.index(tag), "")
    match = re.fullmatch(r"fi(\d+(?:\.\d+)?)", tag)
    return learner + ((1, float(match.group(1)), "") if match else (2, 0.0, tag))


def condition_key(obs: str) -> tuple:
    return (CONDITIONS.index(obs), "") if obs in CONDITIONS else (len(CONDITIONS), obs)


def task_key(task: str) -> tuple:
    return (TASKS.index(task), "") if task in TASKS else (len(TASKS), task)


def label(controller: str) -> str:
    """Column label of a controller tag: mc -> MC, fi300 -> FI300; of another learner's key:
    mc@sb3_sac -> MC (SB3)."""
    tag, algo = split_key(controller)
    return tag.upper() if algo == DEFAULT_ALGO else f"{tag.upper()} ({algo_label(algo)})"


def row_label(freq: int, obs: str) -> str:
    return f"{freq} Hz {obs}"


def tasks(runs: list[Run]) -> list[str]:
    return sorted({r.task for r in runs}, key=task_key)


def columns(runs: list[Run]) -> list[str]:
    """The six study controllers (experiment §4) of each learner seen in `runs` (by_learner's keys; none seen: the
    default learner), then any other controller seen."""
    algos = {split_key(r.controller)[1] for r in runs} or {DEFAULT_ALGO}
    spec = {learner_key(c, a) for a in algos for c in CONTROLLERS}
    return sorted(spec | {r.controller for r in runs}, key=controller_key)


def freqs(runs: list[Run]) -> list[int]:
    return sorted({r.freq for r in runs}, reverse=True)


def conditions(runs: list[Run]) -> list[str]:
    return sorted({r.obs for r in runs}, key=condition_key)


def rows(runs: list[Run]) -> list[tuple[int, str]]:
    """(freq, condition) rows: every frequency seen x every condition seen."""
    return [(f, c) for f in freqs(runs) for c in conditions(runs)]


def missing_cells(runs: list[Run]) -> list[tuple]:
    """(task, freq, obs, controller, seed) of each task's inferred grid without a run folder."""
    out = []
    for task in tasks(runs):
        mine = [r for r in runs if r.task == task]
        have = {(r.freq, r.obs, r.controller, r.seed) for r in mine}
        ctrls = sorted({r.controller for r in mine}, key=controller_key)
        seeds = sorted({r.seed for r in mine})
        for (freq, obs), ctrl, seed in itertools.product(rows(mine), ctrls, seeds):
            if (freq, obs, ctrl, seed) not in have:
                out.append((task, freq, obs, ctrl, seed))
    return out


def duplicates(runs: list[Run]) -> list[list[Run]]:
    """Groups of run folders with the same (task, freq, obs, controller, seed) and body."""
    count = Counter(r.cell + (r.seed, r.body) for r in runs)
    groups = {}
    for r in runs:
        if count[r.cell + (r.seed, r.body)] > 1:
            groups.setdefault(r.cell + (r.seed, r.body), []).append(r)
    return list(groups.values())


def budgets(runs: list[Run]) -> list[int]:
    """The distinct total_frames of the runs (more than one: tables mix budgets)."""
    return sorted({r.total_frames for r in runs if r.total_frames is not None})


def missing_markdown(runs: list[Run], grid_runs: list[Run] | None = None, unknown=()) -> str:
    """missing.md: runs of `runs` not counted as finished, crashed folders of unknown identity
    (`unknown`, CrashedFolder), grid points of `grid_runs` (default: `runs`; the report passes
    the main-body runs) with no run folder, warnings."""
    grid_runs = runs if grid_runs is None else grid_runs
    lines = ["# Missing and failed runs", ""]
    open_runs = [r for r in runs if not r.finished]
    lines += [f"## Runs not counted as finished ({len(open_runs) + len(unknown)})", "",
              "No results.json, or one the report does not trust (status `corrupt`: metrics.csv frames "
              "repeat or go back; `crashed`: crashed at start).", ""]
    if open_runs:
        lines += ["| task | freq | condition | controller | seed | status | last frame | of | error | folder |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in open_runs:
            error = r.problem.replace("|", "\\|")
            last = "no rows" if r.last_frame is None else str(r.last_frame)
            lines.append(f"| {r.task} | {r.freq} Hz | {r.obs} | {label(r.controller)} | {r.seed} | {r.status} "
                         f"| {last} | {r.total_frames or '?'} | {error} | `{r.path}` |")
    if unknown:
        lines += ["", "Crashed at start, identity unknown (no config.yaml, no .hydra/config.yaml):", ""]
        lines += [f"- `{c.path}`: {c.reason}" for c in unknown]
    if not open_runs and not unknown:
        lines.append("None: every run folder found holds results.json.")
    gaps = missing_cells(grid_runs)
    lines += ["", f"## Grid points with no run folder ({len(gaps)})", "",
              "The grid of a task is inferred as the product of the controllers, frequencies, "
              "conditions and seeds seen in that task's runs; points of a larger planned grid "
              "that no run of that task mentions cannot be inferred.", ""]
    if len(grid_runs) < len(runs):
        lines += ["Only runs of each task's main body are in the grid (see README.md); runs of other "
                  "body masses are in mass_sensitivity.md.", ""]
    for task in tasks(grid_runs):
        mine = [r for r in grid_runs if r.task == task]
        ctrls = sorted({r.controller for r in mine}, key=controller_key)
        lines.append(f"- {task}: controllers {', '.join(map(label, ctrls))}; "
                     f"freqs {', '.join(f'{f} Hz' for f in freqs(mine))}; conditions {', '.join(conditions(mine))}; "
                     f"seeds {', '.join(str(s) for s in sorted({r.seed for r in mine}))}")
    lines.append("")
    if gaps:
        lines += ["| task | freq | condition | controller | seed |", "|---|---|---|---|---|"]
        lines += [f"| {t} | {f} Hz | {o} | {label(c)} | {s} |" for t, f, o, c, s in gaps]
    else:
        lines.append("None: every point of the inferred grid has a run folder.")
    warnings = warning_lines(runs)
    if warnings:
        lines += ["", "## Warnings", ""] + [f"- {w}" for w in warnings]
    return "\n".join(lines) + "\n"


def warning_lines(runs: list[Run]) -> list[str]:
    out = []
    for group in duplicates(runs):
        r = group[0]
        body = "" if r.body is None else f", density x mass_scale {r.body:g},"
        out.append(f"{len(group)} run folders for {r.task} {r.freq} Hz {r.obs} {label(r.controller)} seed {r.seed}"
                   f"{body} (all pooled): " + ", ".join(f"`{g.path}`" for g in group))
    blown = [r for r in runs if r.finished and r.results.get("unstable_episodes", 0)]
    if blown:
        out.append(f"{len(blown)} run(s) had final-evaluation episodes ended by an unstable simulation "
                   "(counted as falls): " + ", ".join(f"`{r.path}` ({r.results['unstable_episodes']} of "
                                                      f"{r.results['episodes']})" for r in blown))
    unread = [r for r in runs if r.episodes_error]
    if unread:
        out.append(f"{len(unread)} run(s) with an unreadable episodes.csv (marl_eval.json takes their results.json "
                   "means instead): " + ", ".join(f"`{r.path}` ({r.episodes_error})" for r in unread))
    unread_at = [r for r in runs if r.results_at_errors]
    if unread_at:
        out.append(f"{len(unread_at)} run(s) with unreadable results_at/ files (left out of budgets_at.md): "
                   + ", ".join(f"`{r.path}` ({'; '.join(r.results_at_errors)})" for r in unread_at))
    if len(budgets(runs)) > 1:
        out.append(f"runs have different training budgets (total_frames {', '.join(map(str, budgets(runs)))}); "
                   "the tables pool them: see runs.csv")
    return out
