"""Evaluate a policy on batched episodes (docs/experiment.md §8), and the terrain seeds evaluations use.

Success = reaching the 20 s limit without a fall; normalized return = return / U with
U = (1 + ẋ_d) · T · ν_c (perfect tracking every control step of a T-second episode:
r_hlty + r_for = 1 + ẋ_d per step; 40 ν_c at ẋ_d = 1 m/s, T = 20 s).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from muscoord.checkpoint import write_atomic
from muscoord.config import ConfigError


def upper_bound(control_hz: int, episode_seconds: float, target_velocity: float) -> float:
    """U = best step reward (r_hlty + ẋ_d = 1 + ẋ_d, ẋ_d in m/s) x steps per episode (T ν_c)."""
    return (1.0 + target_velocity) * episode_seconds * control_hz


class EvalSeeds(NamedTuple):
    """The terrain seeds of one run's evaluations (each a `LeggedEnv` seed)."""

    periodic: int   # the evaluations during training (the same terrains every time)
    final: int      # the final evaluation of results.json
    evaluate: int   # runners.evaluate's default
    analyze: int    # runners.analyze's default


def eval_seeds(seed: int, offset: int) -> EvalSeeds:
    """offset + 4 seed + (0, 1, 2, 3): distinct for every run seed in [0, offset) and from every
    training seed, which must be below `offset` (eval.seed_offset); ConfigError otherwise."""
    for name, value in (("seed", seed), ("eval.seed_offset", offset)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ConfigError(f"{name} must be an integer >= 0, got {value!r}")
    if seed >= offset:
        raise ConfigError(
            f"seed {seed} is not below eval.seed_offset = {offset}: its training terrains could be another "
            f"run's evaluation terrains (seeds offset + 4 seed + 0..3); use a seed < {offset} or raise eval.seed_offset"
        )
    base = int(offset) + len(EvalSeeds._fields) * int(seed)
    return EvalSeeds(*(base + k for k in range(len(EvalSeeds._fields))))


def scalars(result: dict) -> dict:
    """The summary entries of an `evaluate` result, without its per-episode lists."""
    return {k: v for k, v in result.items() if not isinstance(v, list)}


def evaluate(policy, env, episodes: int, deterministic: bool = True, gamma: float | None = None) -> dict:
    """Run `episodes` episodes on `env` (batched, fresh terrain at every reset).

    Returns success_rate (fraction), normalized_return_mean/std, return_mean/std,
    forward_speed_mean (m/s over the steps alive), episode lengths, unstable_episodes
    (ended by an unstable simulation, which also counts as a fall), and per-episode
    lists (each of length `episodes`, in episode order) `returns`, `successes`,
    `speeds` (m/s over the steps alive), `lengths` (control steps), `unstable` (bool).
    With `gamma`, also what the learner maximises from the start state: the discounted return
    Σ_t γ^t r_t of each episode (`discounted_returns`) and their mean (`discounted_return_mean`).
    """
    base = env.base_env
    n_env, max_steps = base.num_envs, base.max_steps
    bound = upper_bound(base.control_hz, float(base.task.episode_seconds), float(base.task.target_velocity))
    # per episode; unstable: ended by an unstable simulation (which counts as a fall)
    returns, successes, speeds, lengths, unstable, discounted = [], [], [], [], [], []
    term_sums = {t: [] for t in base.term_names}
    mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with torch.no_grad(), set_exploration_type(mode):
        while len(returns) < episodes:
            td = env.reset()
            ret = torch.zeros(n_env, dtype=torch.float64)
            disc, weight = torch.zeros(n_env, dtype=torch.float64), 1.0  # weight: γ^t
            speed = torch.zeros(n_env, dtype=torch.float64)
            terms = {t: torch.zeros(n_env, dtype=torch.float64) for t in base.term_names}
            steps = torch.zeros(n_env, dtype=torch.long)
            alive = torch.ones(n_env, dtype=torch.bool)
            fell = torch.zeros(n_env, dtype=torch.bool)
            blew_up = torch.zeros(n_env, dtype=torch.bool)
            for _ in range(max_steps):
                td = policy(td)
                nxt = env.step(td)["next"]
                live = alive.to(torch.float64)
                reward = nxt["reward"].squeeze(-1).cpu().double()
                ret += live * reward
                if gamma is not None:
                    disc += live * weight * reward
                    weight *= gamma
                speed += live * nxt["forward_velocity"].squeeze(-1).cpu().double()
                for t in terms:
                    terms[t] += live * nxt["reward_terms", t].squeeze(-1).cpu().double()
                steps += alive.long()
                fell |= alive & nxt["terminated"].squeeze(-1).cpu()
                blew_up |= alive & nxt["unstable"].squeeze(-1).cpu()
                alive &= ~nxt["done"].squeeze(-1).cpu()
                if not alive.any():
                    break
                td = nxt
            take = min(n_env, episodes - len(returns))
            returns += ret[:take].tolist()
            discounted += disc[:take].tolist()
            successes += (~fell[:take]).tolist()
            unstable += blew_up[:take].tolist()
            speeds += (speed[:take] / steps[:take].clamp(min=1)).tolist()
            lengths += steps[:take].tolist()
            for t in terms:
                term_sums[t] += terms[t][:take].tolist()
    r = np.asarray(returns)
    result = {
        "episodes": len(returns),
        "success_rate": float(np.mean(successes)),
        "normalized_return_mean": float(np.mean(r) / bound),
        "normalized_return_std": float(np.std(r) / bound),
        "return_mean": float(np.mean(r)),
        "return_std": float(np.std(r)),
        "forward_speed_mean": float(np.mean(speeds)),
        "episode_length_mean": float(np.mean(lengths)),
        "unstable_episodes": int(sum(unstable)),
        "upper_bound": bound,
        "returns": returns,
        "successes": successes,
        "speeds": speeds,
        "lengths": lengths,
        "unstable": unstable,
    }
    for t, values in term_sums.items():
        result[f"term_{t}_mean"] = float(np.mean(values))
    if gamma is not None:
        result["discounted_returns"] = discounted
        result["discounted_return_mean"] = float(np.mean(discounted))
    return result


# ---------------------------------------------------------------- per-episode scores
EPISODES_FILE = "episodes.csv"
EPISODE_COLUMNS = ("policy", "episode", "return", "normalized_return", "success", "forward_speed", "length",
                   "unstable")
POLICIES = ("deterministic", "stochastic")


def episode_table(result: dict, policy: str = "deterministic") -> list[dict]:
    """One row per episode of an `evaluate` result, keys EPISODE_COLUMNS: policy, episode (0..n-1),
    return, normalized_return (return / upper_bound), success (0/1), forward_speed (m/s),
    length (control steps), unstable (0/1). ValueError for a dict without evaluate's lists."""
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    lists = ("returns", "successes", "speeds", "lengths", "unstable")
    lacking = [k for k in lists + ("upper_bound",) if k not in result]
    if lacking:
        raise ValueError(f"not a result of muscoord.evaluation.evaluate: no {', '.join(lacking)}")
    bound = float(result["upper_bound"])
    return [{"policy": policy, "episode": i, "return": float(ret), "normalized_return": float(ret) / bound,
             "success": int(bool(ok)), "forward_speed": float(speed), "length": int(length),
             "unstable": int(bool(blew))}
            for i, (ret, ok, speed, length, blew) in enumerate(zip(*(result[k] for k in lists)))]


def write_episodes(result: dict, path: str | Path, stochastic: dict | None = None) -> None:
    """Write `path` (a run's episodes.csv): the rows of episode_table(result), then those of the
    `stochastic` evaluation (same terrains, sampled actions) when given; atomic (temp file +
    rename: a kill leaves the old file or none, never a partial one)."""
    rows = episode_table(result) + (episode_table(stochastic, "stochastic") if stochastic is not None else [])
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=EPISODE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    data = text.getvalue().encode()
    write_atomic(Path(path), lambda f: f.write(data))


def read_episodes(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """{policy: {column: array [episodes]}} of an episodes.csv (columns after policy, episode;
    success and unstable as bool, length as int). ValueError naming the file when a column
    is missing or a value is not a number."""
    path = Path(path)
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        lacking = [c for c in EPISODE_COLUMNS if c not in (reader.fieldnames or [])]
        if lacking:
            raise ValueError(f"{path}: not an episodes file (no column {', '.join(lacking)})")
        rows = list(reader)
    out = {}
    for policy in dict.fromkeys(r["policy"] for r in rows):
        mine = [r for r in rows if r["policy"] == policy]
        try:
            table = {c: np.array([float(r[c]) for r in mine]) for c in EPISODE_COLUMNS[2:]}
        except (TypeError, ValueError) as err:
            raise ValueError(f"{path}: a value of policy {policy!r} is not a number ({err})") from None
        for c in ("success", "unstable"):
            table[c] = table[c].astype(bool)
        table["length"] = table["length"].astype(int)
        out[policy] = table
    return out
