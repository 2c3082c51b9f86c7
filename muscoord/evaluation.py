"""Evaluate a policy on batched episodes (SPEC §8).

Success = reaching the 20 s limit without a fall; normalized return = return / U with
U = 40 ν_c (2 per control step, perfect tracking every step of 20 s).
"""

from __future__ import annotations

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type


def upper_bound(control_hz: int, episode_seconds: float = 20.0, best_step: float = 2.0) -> float:
    """U = best step reward x steps per episode = 40 ν_c for 20 s episodes."""
    return best_step * episode_seconds * control_hz


def scalars(result: dict) -> dict:
    """The summary entries of an `evaluate` result, without its per-episode lists."""
    return {k: v for k, v in result.items() if not isinstance(v, list)}


def evaluate(policy, env, episodes: int, deterministic: bool = True) -> dict:
    """Run `episodes` episodes on `env` (batched, fresh terrain at every reset).

    Returns success_rate (fraction), normalized_return_mean/std, return_mean/std,
    forward_speed_mean (m/s over the steps alive), episode lengths, unstable_episodes
    (ended by an unstable simulation, which also counts as a fall), and per-episode
    lists `returns`, `successes`.
    """
    base = env.base_env
    n_env, max_steps = base.num_envs, base.max_steps
    bound = upper_bound(base.control_hz, float(base.task.episode_seconds))
    returns, successes, speeds, lengths = [], [], [], []
    unstable = 0  # episodes ended by an unstable simulation (counted as falls)
    term_sums = {t: [] for t in base.term_names}
    mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with torch.no_grad(), set_exploration_type(mode):
        while len(returns) < episodes:
            td = env.reset()
            ret = torch.zeros(n_env, dtype=torch.float64)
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
                ret += live * nxt["reward"].squeeze(-1).cpu().double()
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
            successes += (~fell[:take]).tolist()
            unstable += int(blew_up[:take].sum())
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
        "unstable_episodes": unstable,
        "upper_bound": bound,
        "returns": returns,
        "successes": successes,
    }
    for t, values in term_sums.items():
        result[f"term_{t}_mean"] = float(np.mean(values))
    return result
