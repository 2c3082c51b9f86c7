"""Budget-aware comparison per (task, freq, condition, controller) -> budget.md/.csv.

Per finished seed, with B = its total_frames and only evaluations at frames <= B:
- at 25 % and 50 % of B: success rate, normalized return and forward speed of the last
  evaluation during training at or before fraction x B that has the value
  (`value_at_budget_fraction`); at 100 %: the final evaluation, results.json;
- final stochastic-policy success, return and speed: results.json's stochastic_* (older runs: none);
- frames to 80 % success: frames of the first evaluation with eval_success_rate >= 0.8,
  "never" (inf) without one (`frames_to_threshold`);
- AUC: trapezoidal integral of eval_normalized_return over frames from the first to the
  last evaluation, divided by that span: the curve's mean height, in normalized-return
  units (one evaluation: its value) (`area_under_curve`).
A cell shows the mean over its seeds (frames to 80 %: the median, "never" counting as
more than any budget, so the median is never when the upper middle seed never got there,
and how many seeds reached it), with a 95% percentile bootstrap CI over seeds (stats.py)
where >= 2 seeds have the value. Unfinished and failed runs are left out, as in the tables.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from muscoord.report import grid, stats
from muscoord.report.collect import Run

FRACTIONS = (0.25, 0.5)
THRESHOLD = 0.8        # success rate (fraction) of "solved"
DASH = "–"
NEVER = math.inf


def _clean(frames, values) -> tuple[np.ndarray, np.ndarray]:
    """frames and values as float arrays, sorted by frames, points without a finite value dropped."""
    f = np.asarray(frames, dtype=float)
    v = np.asarray([np.nan if x is None else x for x in values], dtype=float)
    keep = np.isfinite(f) & np.isfinite(v)
    order = np.argsort(f[keep], kind="stable")
    return f[keep][order], v[keep][order]


def frames_to_threshold(frames, values, threshold: float = THRESHOLD, budget: float | None = None) -> float:
    """Frames of the first point with value >= threshold (at frames <= budget if given); inf if none."""
    f, v = _clean(frames, values)
    hit = (v >= threshold) & (f <= (np.inf if budget is None else budget))
    return float(f[hit][0]) if hit.any() else NEVER


def value_at_budget_fraction(frames, values, fraction: float, total_frames: float) -> float | None:
    """The value of the last point at frames <= fraction x total_frames; None if there is none."""
    f, v = _clean(frames, values)
    before = f <= fraction * total_frames
    return float(v[before][-1]) if before.any() else None


def area_under_curve(frames, values) -> float | None:
    """Trapezoidal integral of values over frames, first to last point, / that span; one point: its value."""
    f, v = _clean(frames, values)
    if len(f) == 0:
        return None
    span = f[-1] - f[0]
    if span == 0:
        return float(v.mean())
    return float(np.sum((v[1:] + v[:-1]) / 2 * np.diff(f)) / span)


def _pct(p: float | None) -> float | None:
    return None if p is None else 100.0 * p


def _key(kind: str, fraction: float) -> str:
    return f"{kind}_{round(100 * fraction)}"


KINDS = ("success", "normalized_return", "forward_speed")
METRICS = ([_key(k, f) for f in FRACTIONS + (1.0,) for k in KINDS] + [f"stochastic_{k}_100" for k in KINDS]
           + ["auc_normalized_return", "frames_to_80"])


def budget_of(run: Run) -> int | None:
    """total_frames of the config, else of results.json, else the last frame."""
    return run.total_frames or (run.results or {}).get("total_frames") or run.last_frame


def seed_values(run: Run) -> dict[str, float | None]:
    """{metric: value or None} of one finished run (success in %, frames_to_80 inf for never)."""
    total = budget_of(run)
    evals = [e for e in run.evals if total is None or e.frames <= total]
    frames = [e.frames for e in evals]
    column = {"success": [e.success_rate for e in evals], "normalized_return": [e.normalized_return for e in evals],
              "forward_speed": [e.forward_speed for e in evals]}
    res = run.results or {}
    final = {"success": _pct(_num(res.get("success_rate"))),
             "normalized_return": _num(res.get("normalized_return_mean")),
             "forward_speed": _num(res.get("forward_speed_mean"))}
    stoch = {"success": _pct(_num(res.get("stochastic_success_rate"))),
             "normalized_return": _num(res.get("stochastic_normalized_return_mean")),
             "forward_speed": _num(res.get("stochastic_forward_speed_mean"))}
    out = {}
    for fraction in FRACTIONS:
        for kind in KINDS:
            value = None if total is None else value_at_budget_fraction(frames, column[kind], fraction, total)
            out[_key(kind, fraction)] = _pct(value) if kind == "success" else value
    for kind in KINDS:
        out[_key(kind, 1.0)] = final[kind]
        out[f"stochastic_{kind}_100"] = stoch[kind]
    out["auc_normalized_return"] = area_under_curve(frames, column["normalized_return"])
    has_success = any(s is not None for s in column["success"])
    out["frames_to_80"] = frames_to_threshold(frames, column["success"], THRESHOLD, total) if has_success else None
    return out


def _num(x) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


@dataclass
class Stat:
    value: float          # mean over seeds (frames_to_80: median; inf = never)
    low: float | None     # 95% bootstrap CI, None with n < 2
    high: float | None
    n: int                # seeds with the value


def aggregate(values: list[float | None], median: bool = False) -> Stat | None:
    x = [v for v in values if v is not None]
    if not x:
        return None
    statistic = np.median if median else np.mean
    value = float(statistic(np.asarray(x, dtype=float)))
    if len(x) < 2:
        return Stat(value, None, None, 1)
    low, high = stats.bootstrap_ci([x], statistic=statistic, method="inverted_cdf" if median else "linear")
    return Stat(value, low, high, len(x))


@dataclass
class CellBudget:
    seeds: int
    budgets: list[int]
    stats: dict[str, Stat | None]
    reached: int          # seeds that reached 80 % success
    with_success: int     # seeds whose metrics.csv has eval_success_rate


def cell(runs: list[Run]) -> CellBudget | None:
    """The budget numbers of one cell's finished runs; None when none finished."""
    done = [r for r in runs if r.finished]
    if not done:
        return None
    per_seed = [seed_values(r) for r in done]
    out = {m: aggregate([s[m] for s in per_seed], median=(m == "frames_to_80")) for m in METRICS}
    ftt = [s["frames_to_80"] for s in per_seed if s["frames_to_80"] is not None]
    return CellBudget(seeds=len(done), budgets=sorted({b for b in map(budget_of, done) if b is not None}),
                      stats=out, reached=sum(math.isfinite(v) for v in ftt), with_success=len(ftt))


def cells(runs: list[Run]) -> dict[tuple, CellBudget]:
    """{(task, freq, obs, controller): CellBudget} of every cell with a finished run, in table order."""
    by_cell = {}
    for r in runs:
        by_cell.setdefault(r.cell, []).append(r)
    order = sorted(by_cell, key=lambda c: (grid.task_key(c[0]), -c[1], grid.condition_key(c[2]),
                                           grid.controller_key(c[3])))
    out = {c: cell(by_cell[c]) for c in order}
    return {c: b for c, b in out.items() if b is not None}


def _fmt(x: float, digits: int) -> str:
    return "never" if x == NEVER else f"{x:.{digits}f}"


def show(s: Stat | None, digits: int) -> str:
    """'value [low, high]' (no CI with one seed), '–' without a value."""
    if s is None:
        return DASH
    text = _fmt(s.value, digits)
    return text if s.low is None else f"{text} [{_fmt(s.low, digits)}, {_fmt(s.high, digits)}]"


def _success_cell(b: CellBudget, key: str) -> str:
    """Success % [CI] · forward speed, with 'n of N seeds' when not every seed has it."""
    s, v = b.stats[key], b.stats[key.replace("success", "forward_speed")]
    if s is None:
        return DASH
    speed = DASH if v is None else f"{v.value:.2f} m/s"
    part = "" if s.n == b.seeds else f" ({s.n} of {b.seeds} seeds)"
    return f"{show(s, 1)} · {speed}{part}"


def markdown(runs: list[Run]) -> str:
    """budget.md: per task, success/speed at budget points and return/AUC/frames to 80 %."""
    table = cells(runs)
    pcts = [round(100 * f) for f in FRACTIONS]
    lines = ["# Budget-aware comparison", "",
             "Per finished seed with budget B = total_frames: at " + ", ".join(f"{p} %" for p in pcts)
             + " of B, the last evaluation during training at or before that many frames (deterministic "
             "policy, eval.episodes episodes); at 100 %, the final evaluation (results.json, "
             "eval.final_episodes episodes), beside it the same evaluation with the stochastic policy "
             f"(results.json stochastic_*; {DASH} in older runs). Success rate in % · mean forward speed "
             "(m/s) of the same evaluation: a high success at ~0 m/s is standing, not hopping. "
             "Frames to 80 %: frames of the first evaluation with success >= 80 %, never if none within "
             "B; median over seeds (never counts as more than any budget) and seeds that reached it. "
             "AUC: trapezoidal integral of the eval normalized return over frames from the first to the "
             "last evaluation, divided by that span (the curve's mean height, normalized-return units). "
             "Values: mean over seeds (frames: median) [95% percentile bootstrap CI over seeds, "
             f"{stats.REPS} resamples, fixed seed; only with >= 2 seeds]. n: finished seeds; unfinished "
             "runs are left out.", ""]
    for task in grid.tasks(runs):
        mine = [(c, b) for c, b in table.items() if c[0] == task]
        if not mine:
            continue
        lines += [f"## {task}: success rate (%) · forward speed", "",
                  "| freq condition | controller | n | budget | " + " | ".join(f"{p} %" for p in pcts)
                  + " | 100 % (final) | 100 % stochastic |", "|---|---|---|---|" + "---|" * (len(pcts) + 2)]
        for (_, freq, obs, ctrl), b in mine:
            shown = [_success_cell(b, _key("success", f)) for f in FRACTIONS + (1.0,)]
            shown.append(_success_cell(b, "stochastic_success_100"))
            lines.append(f"| {grid.row_label(freq, obs)} | {grid.label(ctrl)} | {b.seeds} | "
                         f"{'/'.join(map(str, b.budgets)) or '?'} | " + " | ".join(shown) + " |")
        lines += ["", f"## {task}: normalized return and sample efficiency", "",
                  "| freq condition | controller | n | " + " | ".join(f"return {p} %" for p in pcts)
                  + " | return 100 % | return 100 % stochastic | AUC | frames to 80 % success (reached) |",
                  "|---|---|---|" + "---|" * (len(pcts) + 4)]
        for (_, freq, obs, ctrl), b in mine:
            shown = [show(b.stats[_key("normalized_return", f)], 3) for f in FRACTIONS + (1.0,)]
            shown += [show(b.stats["stochastic_normalized_return_100"], 3), show(b.stats["auc_normalized_return"], 3)]
            ftt = b.stats["frames_to_80"]
            shown.append(DASH if ftt is None else f"{show(ftt, 0)} ({b.reached}/{b.with_success})")
            lines.append(f"| {grid.row_label(freq, obs)} | {grid.label(ctrl)} | {b.seeds} | "
                         + " | ".join(shown) + " |")
        lines.append("")
    if not table:
        lines.append("No finished run.")
    return "\n".join(lines) + "\n"


def fields() -> list[str]:
    head = ["task", "freq", "condition", "controller", "seeds", "total_frames"]
    head += [f"{m}{suffix}" for m in METRICS for suffix in ("", "_ci_low", "_ci_high", "_n")]
    return head + ["frames_to_80_reached"]


def write_csv(runs: list[Run], path: Path) -> None:
    """budget.csv: one row per cell; per metric value, 95% CI, seeds with it; empty where none.

    Success in %, speed in m/s; frames_to_80 (median) and its CI are inf for never."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(fields())
        for (task, freq, obs, ctrl), b in cells(runs).items():
            row = [task, freq, obs, ctrl, b.seeds, ";".join(map(str, b.budgets))]
            for m in METRICS:
                s = b.stats[m]
                row += ["", "", "", 0] if s is None else [s.value, _blank(s.low), _blank(s.high), s.n]
            writer.writerow(row + [b.reached])


def _blank(x: float | None):
    return "" if x is None else x
