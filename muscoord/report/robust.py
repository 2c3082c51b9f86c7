"""Beyond the mean: IQM with bootstrap CIs and P(MC > X) per cell -> statistics.md/.csv.

The score of a run is its final normalized_return_mean (and success_rate, in %); n is
the number of finished seeds of a cell. Per (task, freq, condition, controller): IQM of
the seeds' scores with a 95% bootstrap CI. Per task and controller, over all conditions
("all"): IQM of every run's score, CI from a bootstrap stratified by (freq, condition).
Per condition: P(MC > X) on normalized return for each other controller X, CI from
resampling both sets of seeds; "all": the mean P over the conditions both have. With runs
of several learners (grid.by_learner's keys, mc@sb3_sac) each learner's MC is compared
with that learner's other controllers: P(MC (SB3) > FI300 (SB3)).
"""

from __future__ import annotations

import csv
from pathlib import Path

from muscoord.report import grid, stats
from muscoord.report.collect import Run

REFERENCE = "mc"
FIELDS = ["task", "freq", "condition", "statistic", "controller", "versus", "n", "n_versus",
          "value", "ci_low", "ci_high"]


def scores(runs: list[Run]) -> dict[tuple, dict[str, list[float]]]:
    """{(freq, obs, controller): {"normalized_return": [...], "success_rate": [... %]}} of finished runs."""
    out = {}
    for r in runs:
        if r.finished:
            s = out.setdefault((r.freq, r.obs, r.controller), {"normalized_return": [], "success_rate": []})
            s["normalized_return"].append(float(r.results["normalized_return_mean"]))
            s["success_rate"].append(100.0 * float(r.results["success_rate"]))
    return out


def rows(runs: list[Run]) -> list[dict]:
    """statistics.csv rows of all tasks."""
    out = []
    for task in grid.tasks(runs):
        mine = [r for r in runs if r.task == task]
        table = scores(mine)
        ctrls = [c for c in grid.columns(mine) if any(k[2] == c for k in table)]
        for metric in ("normalized_return", "success_rate"):
            for ctrl in ctrls:
                strata = []
                for freq, obs in grid.rows(mine):
                    x = table.get((freq, obs, ctrl), {}).get(metric)
                    if x:
                        strata.append(x)
                        out.append(dict(task=task, freq=freq, condition=obs, statistic=f"iqm_{metric}",
                                        controller=ctrl, n=len(x), value=stats.iqm(x),
                                        **_ci(stats.bootstrap_ci([x]))))
                pooled = [v for x in strata for v in x]
                out.append(dict(task=task, freq="all", condition="all", statistic=f"iqm_{metric}",
                                controller=ctrl, n=len(pooled), value=stats.iqm(pooled),
                                **_ci(stats.bootstrap_ci(strata))))
        for ref, other in _pairs(ctrls):
            pairs = []
            for freq, obs in grid.rows(mine):
                x = table.get((freq, obs, ref), {}).get("normalized_return")
                y = table.get((freq, obs, other), {}).get("normalized_return")
                if x and y:
                    pairs.append((x, y))
                    out.append(dict(task=task, freq=freq, condition=obs, statistic="poi_normalized_return",
                                    controller=ref, versus=other, n=len(x), n_versus=len(y),
                                    value=stats.probability_of_improvement(x, y), **_ci(stats.poi_ci([(x, y)]))))
            if pairs:
                out.append(dict(task=task, freq="all", condition="all", statistic="poi_normalized_return",
                                controller=ref, versus=other, n=sum(len(x) for x, _ in pairs),
                                n_versus=sum(len(y) for _, y in pairs), value=stats.mean_poi(pairs),
                                **_ci(stats.poi_ci(pairs))))
    return [{k: row.get(k, "") for k in FIELDS} for row in out]


def _pairs(ctrls: list[str]) -> list[tuple[str, str]]:
    """(MC of a learner, another controller of that learner) for every learner whose MC is in `ctrls`."""
    out = []
    for ref in ctrls:
        tag, algo = grid.split_key(ref)
        if tag == REFERENCE:
            out += [(ref, c) for c in ctrls if c != ref and grid.split_key(c)[1] == algo]
    return out


def _ci(interval: tuple[float, float]) -> dict:
    return {"ci_low": interval[0], "ci_high": interval[1]}


def write_csv(table: list[dict], path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(table)


def _order(row: dict) -> tuple:
    """Conditions in table order ("all" last), then controllers."""
    where = (1, 0, ()) if row["freq"] == "all" else (0, -row["freq"], grid.condition_key(row["condition"]))
    return where + (grid.controller_key(row["controller"]),)


def _where(row: dict) -> str:
    return "all conditions" if row["freq"] == "all" else f"{row['freq']} Hz {row['condition']}"


def markdown(table: list[dict]) -> str:
    """statistics.md from the rows of `rows`."""
    digits = {"iqm_normalized_return": 3, "iqm_success_rate": 1, "poi_normalized_return": 2}

    def show(row):
        d = digits[row["statistic"]]
        return f"{row['value']:.{d}f} [{row['ci_low']:.{d}f}, {row['ci_high']:.{d}f}]"

    lines = ["# Beyond the mean", "",
             "Score of a run: its final normalized return (mean over its evaluation episodes) or its "
             "success rate (%). n: finished seeds. IQM: mean of the middle half of the seeds' scores "
             "(floor(n/4) dropped at each end, so for n < 4 it is the plain mean). [low, high]: 95% "
             f"percentile bootstrap CI ({stats.REPS} resamples, fixed seed); \"all conditions\" "
             "resamples seeds within each (freq, condition). P(MC > X): probability that a random MC "
             "seed has a higher normalized return than a random X seed (ties count 1/2), CI from "
             "resampling both; over all conditions, the mean P of the conditions both have. With few "
             "seeds the CIs are wide in truth but can look narrow (n = 1: zero width); read n.", ""]
    for task in dict.fromkeys(r["task"] for r in table):
        mine = [r for r in table if r["task"] == task]
        iqm = {(r["freq"], r["condition"], r["controller"]): r for r in mine if r["statistic"] == "iqm_success_rate"}
        lines += [f"## {task}: IQM per cell", "",
                  "| freq condition | controller | n | IQM normalized return [95% CI] | IQM success % [95% CI] |",
                  "|---|---|---|---|---|"]
        for r in sorted((r for r in mine if r["statistic"] == "iqm_normalized_return"), key=_order):
            s = iqm[(r["freq"], r["condition"], r["controller"])]
            lines.append(f"| {_where(r)} | {grid.label(r['controller'])} | {r['n']} | {show(r)} | {show(s)} |")
        poi = [r for r in mine if r["statistic"] == "poi_normalized_return"]
        lines += ["", f"## {task}: probability of improvement P(MC > X), normalized return", ""]
        if not poi:
            lines += ["No condition has finished runs of MC and of another controller.", ""]
            continue
        others = list(dict.fromkeys(r["versus"] for r in poi))
        ref = {r["versus"]: r["controller"] for r in poi}
        where = list(dict.fromkeys(_where(r) for r in poi))
        cell = {(_where(r), r["versus"]): r for r in poi}
        lines += ["| freq condition | " + " | ".join(f"P({grid.label(ref[o])} > {grid.label(o)})" for o in others)
                  + " |",
                  "|---|" + "---|" * len(others)]
        for w in where:
            shown = [f"{show(cell[(w, o)])} (n {cell[(w, o)]['n']} v {cell[(w, o)]['n_versus']})"
                     if (w, o) in cell else "–" for o in others]
            lines.append(f"| {w} | " + " | ".join(shown) + " |")
        lines.append("")
    return "\n".join(lines) + "\n"
