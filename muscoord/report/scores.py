"""Per-run scores for others to analyse: scores.npz (rliable's shape) and marl_eval.json.

scores.npz holds, for every metric of METRICS and every controller, an array
[seeds x cells] of the finished runs' final scores (results.json), NaN where that seed
of that cell has no finished run, under the key "<metric>/<controller>":

    cells       [n_cells] str    "<task>/<freq>hz/<condition>", in table order (task, freq
                                  descending, condition in experiment §5 order)
    cell_task, cell_freq, cell_condition   [n_cells]   the same, one field each
    seeds       [n_seeds] int    the row of each seed (every seed with a finished run)
    controllers [n_ctrl] str     controller tags (mc, mo, fi300, ...), column order; a run of another
                                  learner than TorchRL's SAC: tag@algo (mc@sb3_sac, grid.by_learner)
    metrics     [n_metrics] str  the metrics present

    s = load("report/scores.npz")
    s.scores["normalized_return"]["mc"]          # [seeds x cells], NaN where missing
    s.complete("normalized_return")              # {ctrl: [runs x cells]} without NaN, for rliable

Only each task's main-body runs are in it (body.py); where two folders hold one seed of
a cell, the first by path is taken. marl_eval.json follows marl-eval's raw-data format:
{env (task): {task ("<freq>hz_<condition>"): {algorithm (controller): {"seed_<k>":
{"step_<i>": {"step_count": frames, metric: [value]}, ..., "absolute_metrics": {metric:
[per-episode values]}}}}}}: the steps are metrics.csv's evaluations during training (one
value each: the mean over that evaluation's episodes); absolute_metrics the final
evaluation, per episode from episodes.csv, else the one mean of results.json.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from muscoord.report import grid
from muscoord.report.collect import Run

# metric in scores.npz: results.json key (fractions as in results.json: success_rate 0..1)
METRICS = {
    "success_rate": "success_rate",
    "normalized_return": "normalized_return_mean",
    "return": "return_mean",
    "forward_speed": "forward_speed_mean",
    "episode_length": "episode_length_mean",
    "stochastic_success_rate": "stochastic_success_rate",
    "stochastic_normalized_return": "stochastic_normalized_return_mean",
    "stochastic_forward_speed": "stochastic_forward_speed_mean",
}
# marl-eval metric: (metrics.csv evaluation field of EvalPoint, episodes.csv column, results.json key)
MARL_METRICS = {
    "normalized_return": ("normalized_return", "normalized_return", "normalized_return_mean"),
    "success_rate": ("success_rate", "success", "success_rate"),
    "forward_speed": ("forward_speed", "forward_speed", "forward_speed_mean"),
    "return": (None, "return", "return_mean"),
    "episode_length": (None, "length", "episode_length_mean"),
}


def cell_name(task: str, freq: int, obs: str) -> str:
    return f"{task}/{freq}hz/{obs}"


@dataclass
class Scores:
    """Final scores of finished runs: scores[metric][controller] is [seeds x cells], NaN where missing."""

    cells: list[tuple[str, int, str]]          # (task, freq, condition) per column
    seeds: list[int]                           # seed per row
    controllers: list[str]
    scores: dict[str, dict[str, np.ndarray]]

    @property
    def cell_names(self) -> list[str]:
        return [cell_name(*c) for c in self.cells]

    def complete(self, metric: str, cells: list[int] | None = None) -> dict[str, np.ndarray]:
        """{controller: [runs x cells]} without NaN, as rliable takes it: the columns `cells`
        (indices; default all) where every controller has a finished run, and per controller
        the seeds (rows) finished in all of those columns. Controllers with no such seed left out."""
        if metric not in self.scores:
            raise KeyError(f"no metric {metric!r} in these scores; there are {', '.join(self.scores)}")
        table = self.scores[metric]
        keep = list(range(len(self.cells))) if cells is None else list(cells)
        keep = [j for j in keep if all(np.isfinite(x[:, j]).any() for x in table.values())]
        out = {}
        for ctrl, x in table.items():
            rows = x[:, keep][np.isfinite(x[:, keep]).all(axis=1)]
            if keep and len(rows):
                out[ctrl] = rows
        return out

    def task_columns(self, task: str) -> list[int]:
        return [j for j, c in enumerate(self.cells) if c[0] == task]


def _first_by_seed(runs: list[Run]) -> dict[tuple, Run]:
    """{(task, freq, obs, controller, seed): the first finished run by path}."""
    out = {}
    for r in sorted((r for r in runs if r.finished), key=lambda r: str(r.path)):
        out.setdefault(r.cell + (r.seed,), r)
    return out


def collect_scores(runs: list[Run]) -> Scores:
    """The Scores of the finished runs among `runs` (the report passes the main-body runs).
    Metrics no run reports (stochastic_* in older runs) are left out."""
    done = _first_by_seed(runs)
    finished = [r for r in runs if r.finished]
    have = {k[:3] for k in done}
    cells = [(t, f, o) for t in grid.tasks(finished) for f, o in grid.rows([r for r in finished if r.task == t])
             if (t, f, o) in have]
    seeds = sorted({r.seed for r in finished})
    ctrls = sorted({r.controller for r in finished}, key=grid.controller_key)
    row, col = {s: i for i, s in enumerate(seeds)}, {c: j for j, c in enumerate(cells)}
    scores = {}
    for metric, key in METRICS.items():
        table = {c: np.full((len(seeds), len(cells)), np.nan) for c in ctrls}
        seen = False
        for (task, freq, obs, ctrl, seed), r in done.items():
            value = r.results.get(key)
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                table[ctrl][row[seed], col[(task, freq, obs)]] = float(value)
                seen = True
        if seen:
            scores[metric] = table
    return Scores(cells=cells, seeds=seeds, controllers=ctrls, scores=scores)


def write_npz(s: Scores, path: Path) -> None:
    """scores.npz as the module docstring says (no pickled objects: np.load needs no allow_pickle)."""
    arrays = {f"{m}/{c}": x for m, table in s.scores.items() for c, x in table.items()}
    np.savez(path, cells=np.array(s.cell_names, dtype=str), cell_task=np.array([c[0] for c in s.cells], dtype=str),
             cell_freq=np.array([c[1] for c in s.cells], dtype=int),
             cell_condition=np.array([c[2] for c in s.cells], dtype=str),
             seeds=np.array(s.seeds, dtype=int), controllers=np.array(s.controllers, dtype=str),
             metrics=np.array(list(s.scores), dtype=str), **arrays)


def load(path: str | Path) -> Scores:
    """The Scores of a scores.npz; ValueError naming the file when it is not one."""
    with np.load(path) as z:
        try:
            cells = [(str(t), int(f), str(o)) for t, f, o in zip(z["cell_task"], z["cell_freq"], z["cell_condition"])]
            ctrls = [str(c) for c in z["controllers"]]
            scores = {str(m): {c: z[f"{m}/{c}"] for c in ctrls} for m in z["metrics"]}
            return Scores(cells=cells, seeds=[int(s) for s in z["seeds"]], controllers=ctrls, scores=scores)
        except KeyError as err:
            raise ValueError(f"{path} is not a scores.npz of runners.report (no {err})") from None


def marl_eval(runs: list[Run]) -> dict:
    """The marl-eval raw-data dict of the finished runs (see the module docstring)."""
    out = {}
    for (task, freq, obs, ctrl, seed), r in sorted(_first_by_seed(runs).items(),
                                                   key=lambda kv: (grid.task_key(kv[0][0]), -kv[0][1],
                                                                   grid.condition_key(kv[0][2]),
                                                                   grid.controller_key(kv[0][3]), kv[0][4])):
        run = {}
        for i, point in enumerate(r.evals):
            step = {"step_count": point.frames}
            for metric, (field, _, _) in MARL_METRICS.items():
                value = getattr(point, field) if field else None
                if value is not None:
                    step[metric] = [value]
            run[f"step_{i}"] = step
        final = (r.episodes or {}).get("deterministic")
        absolute = {}
        for metric, (_, column, key) in MARL_METRICS.items():
            if final is not None:
                absolute[metric] = [float(v) for v in final[column]]
            elif isinstance(r.results.get(key), (int, float)):
                absolute[metric] = [float(r.results[key])]
        run["absolute_metrics"] = absolute
        out.setdefault(task, {}).setdefault(f"{freq}hz_{obs}", {}).setdefault(ctrl, {})[f"seed_{seed}"] = run
    return out


def write_marl_eval(runs: list[Run], path: Path) -> None:
    path.write_text(json.dumps(marl_eval(runs), indent=1) + "\n")
