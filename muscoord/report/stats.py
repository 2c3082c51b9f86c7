"""Robust aggregates over few seeds (Agarwal et al. 2021, "Deep RL at the edge of the
statistical precipice"): interquartile mean, stratified bootstrap CIs, probability of
improvement. Plain numpy, deterministic for a given `seed`.

Why not call `rliable`: rliable 1.2 requires arch (which pulls pandas and statsmodels),
seaborn and pandas, and bootstraps one resample at a time in Python; these few lines
vectorize the resamples and allow cells with unequal seed counts. The definitions are
rliable's: IQM = scipy.stats.trim_mean(x, 0.25) (drop floor(n/4) scores at each end),
percentile bootstrap CIs, P(X > Y) = P(x > y) + P(x = y) / 2 over all pairs of one
score of each; tests/test_scores.py checks them against rliable itself (the optional
extra `muscoord[stats]`, which CI installs). aggregates.py adds rliable's median, mean,
optimality gap and performance profiles.

    iqm(x)                                      # scalar
    bootstrap_ci([x_stratum1, ...], iqm)        # (low, high): resample within each stratum
    difference_ci(x, y)                         # (low, high) of mean(x) - mean(y), unpaired
    probability_of_improvement(x, y)            # scalar in [0, 1]
    poi_ci([(x1, y1), ...])                     # (low, high) of the mean P over strata
"""

from __future__ import annotations

import numpy as np

REPS = 10_000   # bootstrap resamples
LEVEL = 0.95


def iqm(scores, axis: int = -1) -> np.ndarray | float:
    """Interquartile mean along `axis`: the mean of the middle half (floor(n/4) cut at each end)."""
    x = np.sort(np.asarray(scores, dtype=float), axis=axis)
    n = x.shape[axis]
    cut = int(0.25 * n)
    return np.take(x, np.arange(cut, n - cut), axis=axis).mean(axis=axis)


def _resample(x: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """[reps, n]: `reps` bootstrap samples of x (with replacement)."""
    x = np.asarray(x, dtype=float)
    return x[rng.integers(0, len(x), size=(reps, len(x)))]


def percentile_interval(samples: np.ndarray, level: float = LEVEL, method: str = "linear") -> tuple[float, float]:
    """The central `level` percentile interval of bootstrap samples [reps] (np.quantile's `method`)."""
    alpha = (1 - level) / 2
    low, high = np.quantile(samples, [alpha, 1 - alpha], method=method)
    return float(low), float(high)


def bootstrap_ci(strata, statistic=iqm, reps: int = REPS, level: float = LEVEL,
                 seed: int = 0, method: str = "linear") -> tuple[float, float]:
    """Percentile CI of statistic(all scores) resampling each stratum on its own.

    `strata` is a list of score arrays (one per condition; one array for a single cell).
    `statistic` maps [reps, N] to [reps] along the last axis. `method`: np.quantile's;
    "inverted_cdf" keeps the bounds at resampled values (scores that may be inf).
    """
    rng = np.random.default_rng(seed)
    samples = np.concatenate([_resample(x, reps, rng) for x in strata], axis=1)
    return percentile_interval(statistic(samples, axis=-1), level, method)


def difference_ci(x, y, reps: int = REPS, level: float = LEVEL, seed: int = 0) -> tuple[float, float]:
    """Percentile CI of mean(x) - mean(y), resampling x and y independently (two unpaired groups)."""
    rng = np.random.default_rng(seed)
    return percentile_interval(_resample(x, reps, rng).mean(axis=1) - _resample(y, reps, rng).mean(axis=1), level)


def _poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) for x [..., n], y [..., m]: ties count one half."""
    diff = x[..., :, None] - y[..., None, :]
    return ((diff > 0) + 0.5 * (diff == 0)).mean(axis=(-2, -1))


def probability_of_improvement(x, y) -> float:
    """P(X > Y) = mean over all pairs (x_i, y_j) of [x_i > y_j] + [x_i = y_j] / 2."""
    return float(_poi(np.asarray(x, dtype=float), np.asarray(y, dtype=float)))


def mean_poi(pairs) -> float:
    """The mean of P(X > Y) over strata: `pairs` = [(x, y), ...]."""
    return float(np.mean([probability_of_improvement(x, y) for x, y in pairs]))


def poi_ci(pairs, reps: int = REPS, level: float = LEVEL, seed: int = 0) -> tuple[float, float]:
    """Percentile CI of mean_poi, resampling x and y independently within each stratum."""
    rng = np.random.default_rng(seed)
    per_stratum = [_poi(_resample(x, reps, rng), _resample(y, reps, rng)) for x, y in pairs]
    return percentile_interval(np.mean(per_stratum, axis=0), level)
