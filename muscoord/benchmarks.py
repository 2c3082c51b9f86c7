"""Speed measurements, side by side in one process on one model (`python -m runners.bench`).

`env_benchmark` times a whole 20 s episode of a standing monoped (MC, uneven ground,
θ_eq = 0, every k = 1000 Nm/rad: the same physics for both contenders) as
(a) a bare C loop, `mujoco.mj_step(model, data, nstep)` on one MjData, and
(b) our composed TorchRL env, `env.step` per control period,
and reports simulated substeps per second of each (all envs counted for (b)), best of
`repeats` interleaved runs, each from episode 0 of seed 0 (same terrain, same start).
"""

from __future__ import annotations

import copy
import time

import mujoco
import numpy as np
import torch

from muscoord.make import make_env

STAND_STIFFNESS = 1000.0  # Nm/rad, every pair


def _standing_action(env) -> torch.Tensor:
    """The normalized MC action for θ_eq = 0 and k = STAND_STIFFNESS on every pair."""
    base = env.base_env
    low, high = base.theta_eq_range[:, 0], base.theta_eq_range[:, 1]
    theta = 2 * (0.0 - low) / (high - low) - 1
    k = np.full(base.n_pairs, 2 * STAND_STIFFNESS / float(base.task.muscles.k_max) - 1)
    a = torch.as_tensor(np.concatenate([theta, k]), dtype=torch.float32)
    return a.expand(base.num_envs, -1).clone()


def _time_env(env, action, control_steps: int) -> float:
    env.set_seed(0)  # episode 0 of seed 0: the terrain and start the bare loop gets
    td = env.reset()
    start = time.perf_counter()
    for _ in range(control_steps):
        td["action"] = action
        td = env.step(td)["next"]
    return time.perf_counter() - start


def _time_bare(env, control_steps: int) -> float:
    """mj_step in C on a copy of env 0's model, from env 0's initial state, same gains."""
    base = env.base_env
    env.set_seed(0)
    env.reset()
    model = copy.copy(base.models[0])
    k = np.full(base.n_pairs, STAND_STIFFNESS)
    model.actuator_gainprm[:, 0] = k
    model.actuator_biasprm[:, 1] = -k
    model.actuator_biasprm[:, 2] = -np.sqrt(base.c_kd * k)
    data = mujoco.MjData(model)
    data.qpos[:] = base._qpos[0]
    data.qvel[:] = base._qvel[0]
    data.ctrl[:] = 0.0  # A θ_eq with θ_eq = 0
    start = time.perf_counter()
    mujoco.mj_step(model, data, nstep=control_steps * base.n_step)
    return time.perf_counter() - start


def env_benchmark(freqs=(3, 20), num_envs=(1, 8), repeats: int = 3, seconds: float = 20.0):
    """Rows of {freq, num_envs, bare_sps, env_sps, ratio, speedup}: substeps per second."""
    rows = []
    for hz in freqs:
        one_env_sps = None
        for n in num_envs:
            env = make_env("monoped", "mc", "nominal", freq=hz, num_envs=n, seed=0)
            base = env.base_env
            steps = int(round(seconds * hz))
            action = _standing_action(env)
            substeps = steps * base.n_step
            bare, ours = float("inf"), float("inf")
            for _ in range(repeats):  # interleaved, so both see the same machine load
                bare = min(bare, _time_bare(env, steps))
                ours = min(ours, _time_env(env, action, steps))
            env_sps = substeps * n / ours
            if one_env_sps is None:
                one_env_sps = env_sps
            rows.append(
                {
                    "freq": hz,
                    "num_envs": n,
                    "threads": base.batch.nthread,
                    "bare_sps": substeps / bare,
                    "env_sps": env_sps,
                    "ratio": env_sps / (substeps / bare),
                    "speedup": env_sps / one_env_sps,
                }
            )
    return rows


def format_env_table(rows) -> str:
    lines = [
        "| ν_c (Hz) | num_envs | threads | bare mj_step (substeps/s) | our env (substeps/s) | env / bare | vs 1 env |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['freq']} | {r['num_envs']} | {r['threads']} | {r['bare_sps']:,.0f} | "
            f"{r['env_sps']:,.0f} | {r['ratio']:.2f} | {r['speedup']:.2f}x |"
        )
    return "\n".join(lines)
