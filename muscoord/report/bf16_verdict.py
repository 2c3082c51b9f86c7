"""The bf16 learning verdict: does bf16 learn as fp32 does? (experiment=bf16_verdict)

    load(tree)                        # {seed: {frames: {metric: value}}} of one precision's runs
    compare(fp32, bf16, frames)       # {metric: Change} of bf16 - fp32, paired by seed
    verdict(changes, margins)         # ALIKE | DIFFERS | UNDECIDED
    markdown(fp32, bf16)              # the verdict's tables, per budget and per seed

The same seeds train in both precisions (MC at 5 Hz substituted, 100k frames, full evaluations
at 50k and 100k; conf/experiment/bf16_verdict.yaml). Per metric (deterministic success in
percentage points, normalized return) the mean of bf16 - fp32 over the seeds that have both,
with its 95 % seed-bootstrap CI (budgets_at's `Change`). At the largest budget the verdict is:

    ALIKE      every metric's CI lies inside ±margin (MARGINS: 10 points, 0.05 by default):
               any difference larger than the margin is ruled out
    DIFFERS    a metric's CI excludes 0 and is not inside its margin: a difference is measured
    UNDECIDED  otherwise: the CI holds 0 but is wider than the margin (too few seeds to tell)

Only ALIKE lets algo.precision=auto pick bf16 (muscoord.hardware.BF16_VERDICT).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from muscoord.report.budgets_at import (DIGITS, FALLING, NA, RISING, SETTLED, SHOWN, UNKNOWN, Change, Margins, _mean_ci,
                                       _values, change_flag)
from muscoord.rundir import RESULTS_AT

ALIKE, DIFFERS, UNDECIDED = "alike", "differs", "undecided"
PRECISIONS = ("fp32", "bf16")
NAMES = {"success": "success (%)", "normalized_return": "normalized return"}
SEED_FOLDER = re.compile(r"seed(\d+)$")


MARGINS = Margins(success=10.0, normalized_return=0.05)  # the verdict's: a difference this small counts as none


def load(tree: str | Path) -> dict[int, dict[int, dict[str, float]]]:
    """{seed: {frames: {metric: value}}} from every .../seed<s>/results_at/<frames>.json below
    `tree` (one precision's runs); success in %. A seed found twice is an error (two cells in one tree)."""
    out: dict[int, dict[int, dict[str, float]]] = {}
    seen: dict[int, Path] = {}
    for results in sorted(Path(tree).rglob(f"{RESULTS_AT}/*.json")):
        folder = results.parent.parent
        match = SEED_FOLDER.match(folder.name)
        if match is None or not results.stem.isdigit():
            continue
        seed = int(match.group(1))
        if seen.setdefault(seed, folder) != folder:
            raise ValueError(f"seed {seed} appears twice below {tree} ({seen[seed]} and {folder}): "
                             f"give one precision's tree of one cell")
        values = _values(json.loads(results.read_text()))
        out.setdefault(seed, {})[int(results.stem)] = {m: v for m, v in values.items() if v is not None}
    return out


def budgets(fp32: dict, bf16: dict) -> list[int]:
    """The budgets at which at least one seed has both precisions' evaluations, in order."""
    return sorted({f for s in set(fp32) & set(bf16) for f in set(fp32[s]) & set(bf16[s])})


def paired(fp32: dict, bf16: dict, frames: int, metric: str) -> dict[int, tuple[float, float]]:
    """{seed: (fp32 value, bf16 value)} at `frames` for the seeds that have both."""
    return {s: (fp32[s][frames][metric], bf16[s][frames][metric]) for s in sorted(set(fp32) & set(bf16))
            if metric in fp32[s].get(frames, {}) and metric in bf16[s].get(frames, {})}


def compare(fp32: dict, bf16: dict, frames: int) -> dict[str, Change | None]:
    """{metric: mean of bf16 - fp32 over the paired seeds, with its 95 % bootstrap CI} at `frames`."""
    out = {}
    for metric in SHOWN:
        pairs = paired(fp32, bf16, frames, metric)
        diffs = [b - a for a, b in pairs.values()]
        out[metric] = Change(*_mean_ci(diffs), len(diffs)) if diffs else None
    return out


# a metric's verdict from the settled test's flag of its difference (budgets_at.change_flag): inside ±margin
# is alike, a CI above or below 0 is a measured difference, anything else is undecided
FROM_FLAG = {SETTLED: ALIKE, RISING: DIFFERS, FALLING: DIFFERS, UNKNOWN: UNDECIDED, NA: UNDECIDED}


def metric_verdict(c: Change | None, margin: float) -> str:
    """One metric's verdict from its paired difference (module docstring)."""
    return FROM_FLAG[change_flag(c, margin)]


def verdict(changes: dict[str, Change | None], margins: Margins = MARGINS) -> str:
    """ALIKE when every metric is, DIFFERS when any metric is, else UNDECIDED."""
    each = [metric_verdict(changes.get(m), margins.of(m)) for m in SHOWN]
    if DIFFERS in each:
        return DIFFERS
    return ALIKE if all(v == ALIKE for v in each) else UNDECIDED


def _f(x: float, digits: int, signed: bool = False) -> str:
    return f"{x:+.{digits}f}" if signed else f"{x:.{digits}f}"


def _change(c: Change | None, digits: int) -> str:
    if c is None:
        return "–"
    ci = "" if c.low is None else f" [{_f(c.low, digits, True)}, {_f(c.high, digits, True)}]"
    return f"{_f(c.value, digits, True)}{ci}"


def markdown(fp32: dict, bf16: dict, margins: Margins = MARGINS) -> str:
    """The verdict: per budget and metric both precisions' means and the paired difference with its
    CI; each seed's values; the verdict at the largest budget, with its definition."""
    at = budgets(fp32, bf16)
    if not at:
        return "No seed has full evaluations in both precisions yet."
    lines = ["| budget | metric | n | fp32 mean | bf16 mean | bf16 − fp32 [95 % CI] | inside ±margin |",
             "|---:|---|---:|---:|---:|---:|---|"]
    for frames in at:
        changes = compare(fp32, bf16, frames)
        for metric in SHOWN:
            pairs = paired(fp32, bf16, frames, metric)
            d, c = DIGITS[metric], changes[metric]
            mean = [_f(float(np.mean([p[i] for p in pairs.values()])), d) for i in (0, 1)]
            inside = metric_verdict(c, margins.of(metric))
            lines.append(f"| {frames // 1000}k | {NAMES[metric]} | {len(pairs)} | {mean[0]} | {mean[1]} | "
                         f"{_change(c, d)} | {inside} (±{margins.of(metric):g}) |")
    last = at[-1]
    lines += ["", f"Each seed at {last // 1000}k, fp32 / bf16:", "",
              "| seed | success (%) | normalized return |", "|---:|---:|---:|"]
    succ, ret = paired(fp32, bf16, last, "success"), paired(fp32, bf16, last, "normalized_return")
    for seed in sorted(set(succ) | set(ret)):
        s = " / ".join(f"{x:.0f}" for x in succ[seed]) if seed in succ else "–"
        r = " / ".join(f"{x:.3f}" for x in ret[seed]) if seed in ret else "–"
        lines.append(f"| {seed} | {s} | {r} |")
    result = verdict(compare(fp32, bf16, last), margins)
    lines += ["", f"**Verdict at {last // 1000}k: {result}.** Alike: every metric's 95 % CI of bf16 − fp32 "
              f"inside ±margin (success ±{margins.success:g} points, normalized return ±"
              f"{margins.normalized_return:g}); differs: a CI excludes 0 and is not inside its margin; "
              f"undecided: otherwise (a CI holds 0 but is wider than its margin)."]
    return "\n".join(lines)
