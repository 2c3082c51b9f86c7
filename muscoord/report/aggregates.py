"""rliable's aggregate metrics and performance profiles with stratified-bootstrap CIs, in numpy.

The same numbers as rliable's `library.get_interval_estimates` with
`metrics.aggregate_{median,iqm,mean,optimality_gap}` and `library.create_performance_profile`
(percentile CIs; tests/test_scores.py holds them to rliable itself), vectorized over the
bootstrap resamples, and for cells with unequal numbers of seeds. A controller's scores are
an array x [seeds x cells] with NaN where a seed of a cell has no run (rliable's
[runs x tasks] where none is NaN):

    median          median over cells of the per-cell mean over seeds
    iqm             mean of the middle half of all scores (floor(N/4) cut at each end)
    mean            mean over cells of the per-cell mean over seeds
    optimality_gap  gamma - mean of min(score, gamma) over all scores (gamma = 1.0: the bound)
    profile(tau)    fraction of all scores > tau

CIs: stratified bootstrap, each cell's seeds resampled with replacement on their own,
percentile interval. Written per task into aggregates.csv (aggregates.write_csv) and
drawn by aggregate_figures.py. Cells compared: those of the task where every controller
with a finished run of the task has one (`common_cells`).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from muscoord.report import stats
from muscoord.report.scores import Scores

AGGREGATES = ("median", "iqm", "mean", "optimality_gap")
TITLES = {"median": "Median", "iqm": "IQM", "mean": "Mean", "optimality_gap": "Optimality gap"}
METRICS = {"normalized_return": "normalized return", "success_rate": "success rate"}  # figure metrics
GAMMA = 1.0          # optimality-gap threshold: normalized return and success rate reach 1.0 at best
REPS = stats.REPS    # interval estimates (rliable's default: 50 000)
PROFILE_REPS = 2000  # performance profiles (rliable's default)
TAUS = np.linspace(0.0, 1.0, 101)
FIELDS = ["task", "metric", "aggregate", "controller", "runs", "cells", "value", "ci_low", "ci_high"]


class Strata:
    """One controller's present scores, cell by cell: `values` [N] (cells contiguous, in column
    order), `counts` [cells] (seeds per cell, each >= 1)."""

    def __init__(self, x):
        x = np.asarray(x, dtype=float)
        if x.ndim != 2:
            raise ValueError(f"scores must be [seeds x cells], got shape {x.shape}")
        columns = [x[np.isfinite(x[:, j]), j] for j in range(x.shape[1])]
        if not columns or any(len(c) == 0 for c in columns):
            raise ValueError("every cell needs at least one score (a column of only NaN)")
        self.values = np.concatenate(columns)
        self.counts = np.array([len(c) for c in columns])
        self.starts = np.concatenate([[0], np.cumsum(self.counts)[:-1]])

    def resample(self, reps: int, rng: np.random.Generator) -> np.ndarray:
        """[reps, N]: each cell's scores drawn with replacement within the cell."""
        idx = [s + rng.integers(0, n, size=(reps, n)) for s, n in zip(self.starts, self.counts)]
        return self.values[np.concatenate(idx, axis=1)]

    def cell_means(self, samples: np.ndarray) -> np.ndarray:
        """[..., N] -> [..., cells]: the mean of each cell's scores."""
        return np.add.reduceat(samples, self.starts, axis=-1) / self.counts


def aggregate(name: str, samples: np.ndarray, strata: Strata, gamma: float = GAMMA) -> np.ndarray:
    """The aggregate `name` of AGGREGATES of samples [..., N] (laid out as `strata`) -> [...]."""
    if name == "median":
        return np.median(strata.cell_means(samples), axis=-1)
    if name == "mean":
        return strata.cell_means(samples).mean(axis=-1)
    if name == "iqm":
        return stats.iqm(samples, axis=-1)
    if name == "optimality_gap":
        return gamma - np.minimum(samples, gamma).mean(axis=-1)
    raise ValueError(f"unknown aggregate {name!r}; one of {', '.join(AGGREGATES)}")


def interval_estimates(x, names=AGGREGATES, reps: int | None = None, level: float = stats.LEVEL, seed: int = 0,
                       gamma: float = GAMMA) -> dict[str, tuple[float, float, float]]:
    """{aggregate: (point estimate, ci_low, ci_high)} of scores x [seeds x cells] (NaN: no run);
    reps default REPS."""
    reps = REPS if reps is None else reps
    strata = Strata(x)
    samples = strata.resample(reps, np.random.default_rng(seed))
    out = {}
    for name in names:
        point = float(aggregate(name, strata.values, strata, gamma))
        out[name] = (point, *stats.percentile_interval(aggregate(name, samples, strata, gamma), level))
    return out


def performance_profile(x, taus=TAUS, reps: int | None = None, level: float = stats.LEVEL,
                        seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(profile, low, high), each [len(taus)]: the fraction of all scores > tau, with its CI;
    reps default PROFILE_REPS."""
    reps = PROFILE_REPS if reps is None else reps
    strata = Strata(x)
    taus = np.asarray(taus, dtype=float)
    profile = (strata.values[:, None] > taus).mean(axis=0)
    samples = strata.resample(reps, np.random.default_rng(seed))
    boot = (samples[:, :, None] > taus).mean(axis=1)           # [reps, taus]
    alpha = (1 - level) / 2
    low, high = np.quantile(boot, [alpha, 1 - alpha], axis=0)
    return profile, low, high


def common_cells(s: Scores, metric: str, task: str) -> tuple[list[int], list[str]]:
    """(column indices, controllers): the task's cells where every controller with a finished
    run of the task (and this metric) has one, and those controllers."""
    table = s.scores.get(metric, {})
    columns = s.task_columns(task)
    ctrls = [c for c in s.controllers if c in table and np.isfinite(table[c][:, columns]).any()]
    keep = [j for j in columns if all(np.isfinite(table[c][:, j]).any() for c in ctrls)]
    return keep, (ctrls if keep else [])


def rows(s: Scores, reps: int | None = None, seed: int = 0) -> list[dict]:
    """aggregates.csv rows: per task, metric of METRICS, aggregate and controller."""
    out = []
    for task in dict.fromkeys(c[0] for c in s.cells):
        for metric in METRICS:
            keep, ctrls = common_cells(s, metric, task)
            for ctrl in ctrls:
                x = s.scores[metric][ctrl][:, keep]
                for name, (value, low, high) in interval_estimates(x, reps=reps, seed=seed).items():
                    out.append(dict(task=task, metric=metric, aggregate=name, controller=ctrl,
                                    runs=int(np.isfinite(x).sum()), cells=len(keep), value=value,
                                    ci_low=low, ci_high=high))
    return out


def write_csv(table: list[dict], path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(table)
