"""The full evaluations at budgets (results_at/<frames>.json) -> budgets_at.md/.csv/.png/.pdf.

Written only when a finished run has results_at/ entries (`Run.results_at`); with
`interim` (`runners.report --interim`) an unfinished run's count too, at the budgets it has
passed, and the page says so at its top. Unlike
budget.py (the periodic evaluations of metrics.csv, eval.episodes episodes each), every
point here is a full evaluation: eval.final_episodes fresh terrains, deterministic and
stochastic policy, at each budget of eval.at_frames and at total_frames.

Per cell (task, freq, condition) and controller (another learner's controller is a column
of its own, grid.by_learner) and per budget that >= 1 seed has: mean over seeds with a 95 %
percentile seed-bootstrap CI (stats.py; >= 2 seeds) and n seeds, for success rate (%) and
normalized return (deterministic; in the csv also stochastic success, stochastic return
and forward speed).

Settled (per cell x controller, `settled`), an equivalence test at its largest budget B_k: per
metric (success rate, normalized return) the mean change from B_{k-1} to B_k, paired by seed over
the seeds that have both, with its 95 % bootstrap CI, reads "settled" when the CI lies inside
±margin (Margins: 5 points, 0.03 by default), else "rising" when it lies above 0, "falling" when
below 0, and "not yet known" when it holds 0 but is wider than the margin. The cell's flag is
"settled" when both metrics are; "rising" / "falling" when a metric is and none goes the other
way; "not yet known" otherwise; "n/a" with fewer than two budgets or fewer than 2 paired seeds.
A noisy cell is no longer "settled" for want of evidence: only a CI narrow enough to rule out a
change larger than the margin is.

Learners (`learner_rows`): where the default learner (sac, TorchRL's SAC) and another
(sb3_sac) share a cell, controller and budget: each one's mean (n seeds) and the difference
of means (sac - other) with a 95 % bootstrap CI resampling each learner's seeds on its own
(>= 2 seeds each; otherwise the difference without a CI), on the page for the deterministic
policy's success and return, in budgets_at_learners.csv for every metric.

budgets_at.csv: a row per cell x controller x budget: per metric mean, CI, n; the paired change
from the series' previous budget (success in percentage points); `settled` on its largest budget's row.
The figure: budgets_at_figure.py.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from muscoord.report import budgets_at_figure, grid, stats
from muscoord.report.budget import DASH, Stat, _num, aggregate
from muscoord.report.collect import Run

FILES = ("budgets_at.md", "budgets_at.csv", "budgets_at.png", "budgets_at.pdf")
LEARNERS_CSV = "budgets_at_learners.csv"
# metric: (results_at key, scale): success in %
METRICS = {"success": ("success_rate", 100.0), "normalized_return": ("normalized_return_mean", 1.0),
           "stochastic_success": ("stochastic_success_rate", 100.0),
           "stochastic_normalized_return": ("stochastic_normalized_return_mean", 1.0),
           "forward_speed": ("forward_speed_mean", 1.0)}
SHOWN = ("success", "normalized_return")   # on the page, in the figure, in the settled flag and learner table
DIGITS = {"success": 1, "normalized_return": 3}
DIFFERS = ("Unlike `budget.md` (the periodic evaluations during training in metrics.csv, eval.episodes episodes "
           "each, 10 by default), every value here is a full evaluation, results_at/<frames>.json: "
           "eval.final_episodes fresh terrains per budget (100 by default), deterministic and stochastic policy.")


@dataclass
class Change:
    """Mean change from one budget to the next, paired by seed."""

    value: float
    low: float | None     # 95 % bootstrap CI; None with < 2 paired seeds
    high: float | None
    n: int                # paired seeds

    @property
    def holds_zero(self) -> bool | None:
        return None if self.low is None else self.low <= 0.0 <= self.high


@dataclass
class Series:
    """One cell x controller: per budget, per run folder, its values."""

    task: str
    freq: int
    obs: str
    controller: str
    values: dict[int, dict[str, dict[str, float | None]]] = field(default_factory=dict)  # frames: run: metric
    seed_of: dict[str, int] = field(default_factory=dict)  # run: its seed

    @property
    def budgets(self) -> list[int]:
        return sorted(self.values)

    def stat(self, frames: int, metric: str) -> Stat | None:
        return aggregate([v[metric] for v in self.values[frames].values()])

    def seeds(self, frames: int) -> int:
        return len(self.values[frames])

    def column(self, frames: int, metric: str) -> dict[str, float]:
        return {run: v[metric] for run, v in self.values.get(frames, {}).items() if v[metric] is not None}


def _values(result: dict) -> dict[str, float | None]:
    out = {}
    for metric, (key, scale) in METRICS.items():
        x = _num(result.get(key))
        out[metric] = None if x is None else scale * x
    return out


def counted(run: Run, interim: bool = False) -> bool:
    """Whether a run's results_at entries count: a finished run's; with `interim`, an
    unfinished one's too (each entry is a whole evaluation at a budget the run has passed)."""
    return bool(run.results_at) and (run.finished or (interim and run.status == "unfinished"))


def series(runs: list[Run], interim: bool = False) -> dict[tuple, Series]:
    """{(task, freq, obs, controller): Series} of the runs with results_at entries that count
    (`counted`: finished, and unfinished with `interim`), in table order."""
    out = {}
    for r in runs:
        if not counted(r, interim):
            continue
        s = out.setdefault(r.cell, Series(*r.cell))
        s.seed_of[str(r.path)] = int(r.seed)
        for frames, result in r.results_at.items():
            s.values.setdefault(frames, {})[str(r.path)] = _values(result)
    order = sorted(out, key=lambda c: (grid.task_key(c[0]), -c[1], grid.condition_key(c[2]), grid.controller_key(c[3])))
    return {c: out[c] for c in order}


def _mean_ci(x: list[float]) -> tuple[float, float | None, float | None]:
    mean = float(np.mean(x))
    if len(x) < 2:
        return mean, None, None
    low, high = stats.bootstrap_ci([x], statistic=np.mean)
    return mean, low, high


def change(s: Series, before: int, after: int, metric: str) -> Change | None:
    """Mean of (value at `after` - value at `before`) over the runs that have both; None without one."""
    a, b = s.column(before, metric), s.column(after, metric)
    diffs = [b[run] - a[run] for run in a if run in b]
    return None if not diffs else Change(*_mean_ci(diffs), len(diffs))


SETTLED, RISING, FALLING, UNKNOWN, NA = "settled", "rising", "falling", "not yet known", "n/a"
FLAGS = (SETTLED, RISING, FALLING, UNKNOWN, NA)


@dataclass(frozen=True)
class Margins:
    """How small a change counts as none: success in percentage points, normalized return in its units."""

    success: float = 5.0
    normalized_return: float = 0.03

    def __post_init__(self):
        for name in SHOWN:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0 and np.isfinite(value)):
                raise ValueError(f"the margin for {name} must be a positive number, got {value!r}")

    def of(self, metric: str) -> float:
        return float(getattr(self, metric))


def change_flag(c: Change | None, margin: float) -> str:
    """One metric's change B_{k-1} -> B_k: SETTLED (95 % CI inside ±margin), RISING (CI above 0),
    FALLING (CI below 0), UNKNOWN (CI holds 0, wider than the margin), NA (no CI: < 2 paired seeds)."""
    if c is None or c.low is None:
        return NA
    if -margin <= c.low and c.high <= margin:
        return SETTLED
    if c.low > 0.0:
        return RISING
    if c.high < 0.0:
        return FALLING
    return UNKNOWN


def combined_flag(flags: list[str]) -> str:
    """The cell's flag from its metrics' flags (change_flag)."""
    if NA in flags:
        return NA
    if all(f == SETTLED for f in flags):
        return SETTLED
    for way, other in ((RISING, FALLING), (FALLING, RISING)):
        if way in flags and other not in flags:
            return way
    return UNKNOWN


def settled(s: Series, margins: Margins = Margins()) -> tuple[str, dict[str, Change | None]]:
    """(one of FLAGS, {metric: change from the second largest budget to the largest})."""
    if len(s.budgets) < 2:
        return NA, {m: None for m in SHOWN}
    before, after = s.budgets[-2:]
    changes = {m: change(s, before, after, m) for m in SHOWN}
    return combined_flag([change_flag(changes[m], margins.of(m)) for m in SHOWN]), changes


@dataclass
class Comparison:
    """One learner against the default at one cell, controller and budget."""

    task: str
    freq: int
    obs: str
    tag: str              # the controller, without the learner
    versus: str           # the other learner's algo
    frames: int
    mine: dict[str, list[float]]      # the default learner's values per metric
    theirs: dict[str, list[float]]

    def difference(self, metric: str) -> Change | None:
        x, y = self.mine[metric], self.theirs[metric]
        if not x or not y:
            return None
        value = float(np.mean(x) - np.mean(y))
        if len(x) < 2 or len(y) < 2:
            return Change(value, None, None, min(len(x), len(y)))
        return Change(value, *stats.difference_ci(x, y), min(len(x), len(y)))


def learner_pairs(table: dict[tuple, Series]) -> list[tuple[Series, Series, str]]:
    """(the default learner's series, another learner's, its algo) for every cell and controller both have."""
    out = []
    for (task, freq, obs, key), s in table.items():
        tag, algo = grid.split_key(key)
        if algo != grid.DEFAULT_ALGO:
            continue
        for (t2, f2, o2, key2), other in table.items():
            tag2, algo2 = grid.split_key(key2)
            if (t2, f2, o2, tag2) == (task, freq, obs, tag) and algo2 != grid.DEFAULT_ALGO:
                out.append((s, other, algo2))
    return out


def per_seed(s: Series, frames: int, metric: str) -> dict[int, float]:
    """{seed: value} of the series' runs at this budget."""
    return {s.seed_of[run]: v for run, v in s.column(frames, metric).items()}


def learner_rows(table: dict[tuple, Series]) -> list[Comparison]:
    """Every (cell, controller, budget) that the default learner and another share (both with >= 1 seed)."""
    out = []
    for s, other, algo2 in learner_pairs(table):
        tag = grid.split_key(s.controller)[0]
        for frames in sorted(set(s.budgets) & set(other.budgets)):
            mine = {m: list(s.column(frames, m).values()) for m in METRICS}
            theirs = {m: list(other.column(frames, m).values()) for m in METRICS}
            if any(mine[m] and theirs[m] for m in SHOWN):
                out.append(Comparison(s.task, s.freq, s.obs, tag, algo2, frames, mine, theirs))
    return out


# ------------------------------------------------------------------------------------ the page
def _f(x: float, digits: int) -> str:
    return f"{x:.{digits}f}"


def show(s: Stat | Change | None, digits: int, signed: bool = False) -> str:
    """'value [low, high]' (no CI: 'value'), '–' without a value."""
    if s is None:
        return DASH
    text = f"{s.value:+.{digits}f}" if signed else _f(s.value, digits)
    return text if s.low is None else f"{text} [{_f(s.low, digits)}, {_f(s.high, digits)}]"


def _change_cell(c: Change | None, digits: int, margin: float) -> str:
    """'+1.2 [-0.4, +2.9] (n 5): settled': the change, its CI, paired seeds and the metric's own flag."""
    return DASH if c is None else f"{show(c, digits, signed=True)} (n {c.n}): {change_flag(c, margin)}"


def _g(x: float) -> str:
    return f"{x:g}"


def definition_lines(margins: Margins = Margins()) -> list[str]:
    return [DIFFERS, "",
            "Per cell and controller (another learner's controller is a column of its own), at each budget "
            "(frames) that at least one finished seed has: mean over seeds [95 % percentile seed-bootstrap CI, "
            f"{stats.REPS} resamples, fixed seed; only with >= 2 seeds], n seeds. Success rate in %, normalized "
            "return = return / upper bound (1.0 is the bound); deterministic policy (stochastic in budgets_at.csv).",
            "",
            "**Settled** is an equivalence test at a cell x controller's largest budget B_k. Per metric, the mean "
            "change from B_{k-1} to B_k (paired by seed over the seeds that have both) with its 95 % bootstrap CI "
            f"reads *{SETTLED}* when the CI lies inside ±margin (success ±{_g(margins.success)} points, normalized "
            f"return ±{_g(margins.normalized_return)}; `runners.report --margin-success/--margin-return`), "
            f"*{RISING}* when it lies above 0, *{FALLING}* when below 0, and *{UNKNOWN}* when it holds 0 but "
            f"is wider than the margin. The cell is *{SETTLED}* when both metrics are, *{RISING}* or *{FALLING}* "
            f"when a metric is and none goes the other way, else *{UNKNOWN}*; *{NA}* with fewer than two "
            "budgets or fewer than 2 paired seeds. A CI that holds 0 is not a plateau: only one narrow enough to "
            "rule out a change larger than the margin is. Few seeds give narrow percentile CIs, so read a "
            "settled flag from 3 seeds with care.", ""]


def _row(s: Series) -> str:
    return f"| {grid.row_label(s.freq, s.obs)} | {grid.label(s.controller)}"


def interim_line(runs: list[Run]) -> str:
    """The warning at the top of an interim page, naming the unfinished runs counted."""
    open_runs = [r for r in runs if counted(r, True) and not r.finished]
    return (f"**Interim** (`runners.report --interim`): besides the finished runs, {len(open_runs)} unfinished "
            f"run{'s' if len(open_runs) != 1 else ''} count at the budgets they have reached (their "
            "results_at/ evaluations, each whole); their larger budgets are still to come, so n differs between "
            "budgets and a cell's figures will change.")


def markdown(runs: list[Run], interim: bool = False, margins: Margins = Margins()) -> str:
    table = series(runs, interim)
    lines = ["# Full evaluations at budgets", ""] + ([interim_line(runs), ""] if interim else []) + definition_lines(margins)
    comparisons = learner_rows(table)
    for task in grid.tasks(runs):
        mine = [s for s in table.values() if s.task == task]
        if not mine:
            continue
        lines += [f"## {task}: success rate (%) and normalized return per budget", "",
                  "| freq condition | controller | frames | n | success (%) | normalized return |",
                  "|---|---|---|---|---|---|"]
        for s in mine:
            for frames in s.budgets:
                lines.append(f"{_row(s)} | {frames} | {s.seeds(frames)} | "
                             + " | ".join(show(s.stat(frames, m), DIGITS[m]) for m in SHOWN) + " |")
        lines += ["", f"## {task}: settled at the largest budget?", "",
                  "| freq condition | controller | budgets | settled | Δ success (pp) B_{k-1} → B_k (n paired) "
                  "| Δ normalized return (n paired) |", "|---|---|---|---|---|---|"]
        for s in mine:
            flag, changes = settled(s, margins)
            budgets = " → ".join(map(str, s.budgets[-2:])) if len(s.budgets) > 1 else str(s.budgets[0])
            lines.append(f"{_row(s)} | {budgets} | {flag} | "
                         + " | ".join(_change_cell(changes[m], DIGITS[m], margins.of(m)) for m in SHOWN) + " |")
        lines.append("")
        theirs = [c for c in comparisons if c.task == task]
        for versus in dict.fromkeys(c.versus for c in theirs):
            a, b = grid.algo_label(grid.DEFAULT_ALGO), grid.algo_label(versus)
            lines += [f"## {task}: learners, {a} ({grid.DEFAULT_ALGO}) − {b} ({versus})", "",
                      f"Mean (n seeds) of each learner and the difference of means {a} − {b} [95 % bootstrap CI, "
                      "each learner's seeds resampled on their own; only with >= 2 seeds of each]; deterministic "
                      f"policy (the stochastic policy's and forward speed in `{LEARNERS_CSV}`).", "",
                      f"| freq condition | controller | frames | success {a} | success {b} | Δ success (pp) "
                      f"| return {a} | return {b} | Δ return |", "|---|---|---|---|---|---|---|---|---|"]
            for c in (c for c in theirs if c.versus == versus):
                cells = []
                for m in SHOWN:
                    d = DIGITS[m]
                    cells += [_mean_n(c.mine[m], d), _mean_n(c.theirs[m], d), show(c.difference(m), d, signed=True)]
                lines.append(f"| {grid.row_label(c.freq, c.obs)} | {grid.label(c.tag)} | {c.frames} | "
                             + " | ".join(cells) + " |")
            lines.append("")
            lines += [f"## {task}: per seed, {a} and {b}", "",
                      f"| freq condition | controller | frames | seed | success {a} (%) | success {b} (%) "
                      f"| return {a} | return {b} |", "|---|---|---|---|---|---|---|---|"]
            for mine, other, algo in learner_pairs(table):
                if mine.task != task or algo != versus:
                    continue
                tag = grid.split_key(mine.controller)[0]
                for frames in sorted(set(mine.budgets) & set(other.budgets)):
                    cols = [(per_seed(x, frames, m), DIGITS[m]) for m in SHOWN for x in (mine, other)]
                    for seed in sorted(set().union(*(c for c, _ in cols))):
                        cells = [_f(c[seed], digits) if seed in c else "-" for c, digits in cols]
                        lines.append(f"| {grid.row_label(mine.freq, mine.obs)} | {grid.label(tag)} | {frames} | "
                                     f"{seed} | " + " | ".join(cells) + " |")
            lines.append("")
    if not table:
        lines.append("No finished run with results_at/ entries.")
    return "\n".join(lines) + "\n"


def _mean_n(x: list[float], digits: int) -> str:
    return DASH if not x else f"{_f(float(np.mean(x)), digits)} ({len(x)})"


# ------------------------------------------------------------------------------------ csv files
def _blank(x) -> object:
    return "" if x is None else x


def _stat_cells(s) -> list:
    return ["", "", "", 0] if s is None else [s.value, _blank(s.low), _blank(s.high), s.n]


def fields() -> list[str]:
    head = ["task", "freq", "condition", "controller", "frames", "seeds"]
    head += [f"{m}{x}" for m in METRICS for x in ("", "_ci_low", "_ci_high", "_n")]
    head += ["previous_frames"] + [f"{m}_change{x}" for m in SHOWN for x in ("", "_ci_low", "_ci_high", "_n")]
    return head + ["settled"]


def write_csv(runs: list[Run], path: Path, interim: bool = False, margins: Margins = Margins()) -> None:
    """budgets_at.csv: a row per cell x controller x budget; success in %; the change from the previous
    budget of the series (paired by seed) and, on the row of its largest budget, the settled flag."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(fields())
        for s in series(runs, interim).values():
            flag = settled(s, margins)[0]
            for i, frames in enumerate(s.budgets):
                row = [s.task, s.freq, s.obs, s.controller, frames, s.seeds(frames)]
                for m in METRICS:
                    row += _stat_cells(s.stat(frames, m))
                before = s.budgets[i - 1] if i else None
                row.append(_blank(before))
                for m in SHOWN:
                    row += _stat_cells(None if before is None else change(s, before, frames, m))
                writer.writerow(row + [flag if frames == s.budgets[-1] else ""])


def write_learners_csv(comparisons: list[Comparison], path: Path) -> None:
    """budgets_at_learners.csv: a row per comparison; per metric (every one of METRICS: the
    stochastic policy's and forward speed too) each learner's mean and n, and the difference."""
    head = ["task", "freq", "condition", "controller", "learner", "versus", "frames"]
    for m in METRICS:
        head += [f"{m}_learner", f"{m}_learner_n", f"{m}_versus", f"{m}_versus_n",
                 f"{m}_difference", f"{m}_difference_ci_low", f"{m}_difference_ci_high"]
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(head)
        for c in comparisons:
            row = [c.task, c.freq, c.obs, c.tag, grid.DEFAULT_ALGO, c.versus, c.frames]
            for m in METRICS:
                x, y, d = c.mine[m], c.theirs[m], c.difference(m)
                row += [float(np.mean(x)) if x else "", len(x), float(np.mean(y)) if y else "", len(y)]
                row += ["", "", ""] if d is None else [d.value, _blank(d.low), _blank(d.high)]
            writer.writerow(row)


# ------------------------------------------------------------------------------------ the report
README_ROW = ("| `budgets_at.md`, `budgets_at.csv`, `budgets_at.png`, `.pdf` | only when a finished run has "
              "results_at/: success (%) and normalized return of the full evaluations at each budget "
              "(eval.at_frames and total_frames, eval.final_episodes fresh terrains each), mean over seeds "
              "[95% bootstrap CI], n; whether each cell x controller is settled at its largest budget; "
              f"learners compared (`{LEARNERS_CSV}`) |")


def write(runs: list[Run], out: Path, interim: bool = False, margins: Margins = Margins()) -> list[Path]:
    """Write the budgets_at files into `out` when a run of `runs` that counts (`counted`) has
    results_at entries, else remove stale ones (of an earlier report into `out`); the paths written."""
    table, comparisons = series(runs, interim), []
    if table:
        (out / FILES[0]).write_text(markdown(runs, interim, margins))
        write_csv(runs, out / FILES[1], interim, margins)
        budgets_at_figure.plot(table, out / "budgets_at")
        comparisons = learner_rows(table)
        if comparisons:
            write_learners_csv(comparisons, out / LEARNERS_CSV)
    written = [n for n in FILES if table] + [LEARNERS_CSV] * bool(comparisons)
    for name in set(FILES + (LEARNERS_CSV,)) - set(written):
        (out / name).unlink(missing_ok=True)
    return [out / n for n in written]


def readme_lines(runs: list[Run], interim: bool = False, margins: Margins = Margins()) -> list[str]:
    """README's section on budgets_at.md ([] when it is not written)."""
    table = series(runs, interim)
    if not table:
        return []
    flags = [settled(s, margins)[0] for s in table.values()]
    budgets = sorted({b for s in table.values() for b in s.budgets})
    shown = ", ".join(map(str, budgets[:12])) + (", …" if len(budgets) > 12 else "")
    return (["## Full evaluations at budgets (`budgets_at.md`)", "",
             f"- {len(table)} cell x controller series with results_at/ evaluations at budgets {shown}; "
             "at the largest budget: " + ", ".join(f"{flags.count(f)} {f}" for f in FLAGS)
             + f" (an equivalence test with margins ±{_g(margins.success)} points and "
             f"±{_g(margins.normalized_return)}; definition in budgets_at.md)."]
            + ([f"- {interim_line(runs)}"] if interim else []) + [""])
