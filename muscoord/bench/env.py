"""The env's speed (`python -m runners.bench env` and `step`), side by side in one process on one model.

`env_benchmark` times a whole 20 s episode of a standing monoped (MC, uneven ground,
θ_eq = 0, every k = 1000 Nm/rad: the same physics for every contender) as
(a) a bare C loop, `mujoco.mj_step(model, data, nstep=N_step)` on one MjData, and
(b) our composed TorchRL env, `env.step` per control period, at one `num_envs`, and
(c) another env's `mujoco.batch` rollouts alone, so that the speedup of many envs can
be read against what the physics itself gains from the thread pool.
The three take turns every control period (a: one period, b: one step, c: one
rollout), so that a drift of the machine's speed, which on a shared VM lasts seconds to
minutes, slows all of them alike; ratios are taken within a round, then the median over
rounds. Each frequency and `num_envs` is timed in its own rounds, as an env of 8 between
the steps of an env of 1 slows the 1 (it leaves the caches to the 8); the rounds of all
of them alternate, so each one's rounds span the whole run. The speedup of many envs over
one comes from rounds of whole episodes of each instead, as the thread pool's work right
before a single-threaded turn slows that turn. Each round runs from episode 0 of seed 0
(same terrain, same start).

`step_breakdown` splits one control step of the same env into its parts (substeps in C,
the env's bookkeeping, controller, observation). The learners' benchmarks are in
muscoord.bench.learners.
"""

from __future__ import annotations

import copy
import time

import mujoco
import numpy as np
import torch

from muscoord.make import make_env
from muscoord.muscles import damping

STAND_STIFFNESS = 1000.0  # Nm/rad, every pair


def cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) clock ticks of all CPUs so far, from Linux's /proc/stat; None elsewhere.

    Steal is the time a virtual machine's CPUs were ready but its host ran something
    else: the share of it over a benchmark says how contended the machine was.
    """
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    ticks = [int(x) for x in fields[1:]]
    return ticks[7], sum(ticks[:8])  # user nice system idle iowait irq softirq steal


def steal_share(before, after) -> float | None:
    """Steal as a share of all CPU time between two `cpu_ticks()` readings, or None."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return (after[0] - before[0]) / (after[1] - before[1])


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


def _standing_rollout(env):
    """`LeggedEnv._rollout` of env (the substeps alone), after a reset to episode 0 of
    seed 0 with the standing gains set."""
    base = env.base_env
    env.set_seed(0)
    env.reset()
    command = np.concatenate([np.zeros(base.n_joints), np.full(base.n_pairs, STAND_STIFFNESS)])
    base._set_impedance(np.tile(command, (base.num_envs, 1)))
    return base._rollout


def _time_rollouts(env, control_steps: int) -> float:
    """Seconds of one episode of the env's substeps alone."""
    rollout = _standing_rollout(env)
    start = time.perf_counter()
    for _ in range(control_steps):
        rollout()
    return time.perf_counter() - start


def _bare_loop(env):
    """A copy of env 0's model with the standing gains and an MjData at env 0's initial
    state (call after env.reset()): what the bare loop steps with mj_step in C."""
    base = env.base_env
    model = copy.copy(base.models[0])
    k = np.full(base.n_pairs, STAND_STIFFNESS)
    model.actuator_gainprm[:, 0] = k
    model.actuator_biasprm[:, 1] = -k
    model.actuator_biasprm[:, 2] = -damping(k, base.c_kd)
    data = mujoco.MjData(model)
    data.qpos[:] = base._qpos[0]
    data.qvel[:] = base._qvel[0]
    data.ctrl[:] = 0.0  # A θ_eq with θ_eq = 0
    return model, data


def _interleaved_round(env, action, physics, control_steps: int) -> np.ndarray:
    """Seconds spent by each contender over `control_steps`, [bare, env, physics].

    The contenders take turns every control period, so that all of them see the same
    machine load: the bare loop's N_step substeps, one `env.step`, then one
    `LeggedEnv._rollout` of `physics`, another env of the same size (its substeps alone).
    All start from episode 0 of seed 0: the same terrain and start.
    """
    env.set_seed(0)
    td = env.reset()
    model, data = _bare_loop(env)
    n_step = env.base_env.n_step
    rollout = _standing_rollout(physics)
    spent = np.zeros(3)
    clock = time.perf_counter
    for _ in range(control_steps):
        start = clock()
        mujoco.mj_step(model, data, nstep=n_step)
        spent[0] += clock() - start
        start = clock()
        td["action"] = action
        td = env.step(td)["next"]
        spent[1] += clock() - start
        start = clock()
        rollout()
        spent[2] += clock() - start
    return spent


class _Cell:
    """One row of `env_benchmark`: at `freq` Hz, an env of `num_envs`, another of the same
    size for its substeps alone, the standing action, and the control steps of an episode."""

    def __init__(self, freq: int, num_envs: int, steps: int):
        self.freq, self.num_envs, self.steps = freq, num_envs, steps
        self.env = make_env("monoped", "mc", "nominal", freq=freq, num_envs=num_envs, seed=0)
        self.physics = make_env("monoped", "mc", "nominal", freq=freq, num_envs=num_envs, seed=0)
        self.action = _standing_action(self.env)


def env_benchmark(freqs=(3, 20), num_envs=(1, 8), repeats: int = 11, seconds: float = 20.0):
    """Rows of {freq, num_envs, threads, bare_sps, env_sps, ratio, ratio_low, ratio_high,
    physics_ratio, speedup, physics_speedup}, one per frequency and `num_envs`.

    env / bare: `repeats` rounds (after one untimed) of `_interleaved_round` per row, each
    a `seconds` episode; round r of every row runs before round r + 1 of any, so that
    each row's rounds span the whole run and a slow phase of the machine lasting a
    minute lands on a few rounds of every row, not on all the rounds of one. *_sps are
    each contender's best round, in substeps per second (all envs' substeps counted).
    `ratio` is the median over rounds of env / bare within a round (`ratio_low`,
    `ratio_high`: its smallest and largest round), `physics_ratio` the same for the
    substeps alone (the same C code as the bare loop: how far apart two equals read here).

    vs 1 env: `repeats` rounds in which, per frequency, each `num_envs` runs one whole
    episode, then its substeps alone do (`_time_rollouts`); `speedup` and
    `physics_speedup` are medians over rounds of substeps/s against the first
    `num_envs`' within the round. Whole episodes here, not turns per step, as the thread
    pool's work right before slows a single-threaded turn (it slowed the bare loop by up
    to 30 %).
    """
    cells = [_Cell(hz, n, steps=int(round(seconds * hz))) for hz in freqs for n in num_envs]
    first = {}  # per frequency, the index of its first num_envs' cell: what "vs 1 env" divides by
    for i, c in enumerate(cells):
        first.setdefault(c.freq, i)
    for c in cells:  # untimed: first-call paths
        _interleaved_round(c.env, c.action, c.physics, c.steps)
    spent = np.zeros((repeats, len(cells), 3))  # [round, cell, (bare, env, substeps alone)] seconds
    episodes = np.zeros((repeats, len(cells), 2))  # [round, cell, (env, substeps alone)] seconds
    for r in range(repeats):
        for i, c in enumerate(cells):
            spent[r, i] = _interleaved_round(c.env, c.action, c.physics, c.steps)
    for r in range(repeats):
        for i, c in enumerate(cells):
            episodes[r, i] = _time_env(c.env, c.action, c.steps), _time_rollouts(c.env, c.steps)

    rows = []
    for i, c in enumerate(cells):
        bare, ours, alone = spent[:, i].T  # [round] each
        substeps = c.steps * c.env.base_env.n_step  # of one env (the bare loop is one)
        n, f = c.num_envs, first[c.freq]
        ratio = n * bare / ours  # [round]: env / bare, in substeps/s
        rate = (n / episodes[:, i]) / (cells[f].num_envs / episodes[:, f])  # [round, (env, alone)], ∝ substeps/s
        rows.append(
            {
                "freq": c.freq,
                "num_envs": n,
                "threads": c.env.base_env.batch.nthread,
                "bare_sps": substeps / bare.min(),
                "env_sps": n * substeps / ours.min(),
                "ratio": float(np.median(ratio)),
                "ratio_low": float(ratio.min()),
                "ratio_high": float(ratio.max()),
                "physics_ratio": float(np.median(n * bare / alone)),
                "speedup": float(np.median(rate[:, 0])),
                "physics_speedup": float(np.median(rate[:, 1])),
            }
        )
    return rows


def format_env_table(rows) -> str:
    lines = [
        "| ν_c (Hz) | num_envs | threads | bare mj_step (substeps/s) | our env (substeps/s) | env / bare "
        "| env / bare, rounds' range | vs 1 env | its substeps alone / bare | its substeps alone, vs 1 env |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['freq']} | {r['num_envs']} | {r['threads']} | {r['bare_sps']:,.0f} | "
            f"{r['env_sps']:,.0f} | {r['ratio']:.2f} | {r['ratio_low']:.2f}–{r['ratio_high']:.2f} | "
            f"{r['speedup']:.2f}x | {r['physics_ratio']:.2f} | {r['physics_speedup']:.2f}x |"
        )
    return "\n".join(lines)


# The goals of the env's speed: one env at 3 Hz keeps at least this share of
# the bare loop's substeps/s, and 8 envs on 2 threads run at least this many times one env.
RATIO_GOAL = (3, 1, 0.9)  # (Hz, num_envs, env / bare)
SPEEDUP_GOAL = (8, 1.6)  # (num_envs, vs 1 env)
BUSY_STEAL = 0.02  # above this CPU steal share a run is read as a busy host's


def format_env_goals(rows, steal: float | None = None) -> str:
    """A line per goal the rows measure, with its value and met / missed; with `steal`
    (the run's CPU steal share) above BUSY_STEAL, a line that the host was busy."""
    lines = []
    hz, n, goal = RATIO_GOAL
    for r in rows:
        if (r["freq"], r["num_envs"]) == (hz, n):
            verdict = "met" if r["ratio"] >= goal else "missed"
            lines.append(f"goal: {hz} Hz, {n} env, env / bare >= {goal}: {r['ratio']:.3f} ({verdict})")
    n, goal = SPEEDUP_GOAL
    for r in rows:
        if r["num_envs"] == n and r["threads"] == 2:
            verdict = "met" if r["speedup"] >= goal else "missed"
            lines.append(f"goal: {r['freq']} Hz, {n} envs on 2 threads >= {goal}x 1 env: "
                         f"{r['speedup']:.2f}x ({verdict})")
    if steal is not None and steal > BUSY_STEAL:
        lines.append(f"the host was busy ({steal:.1%} CPU steal): the env's Python, run on caches the "
                     "physics has just used, slows more than the physics then, and env / bare reads low")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- step
# `step_breakdown` (`python -m runners.bench step`): where one control step of the
# composed env goes, for the same standing monoped (1 env by default): timers around the substeps
# in C, the env's own `_step`, the inverse transforms (the controller) and the forward
# transforms (the observation), in the best of `repeats` 20 s episodes. The rest is
# the call itself, its shallow clone of the input and the loop.


def step_breakdown(freq: int = 3, repeats: int = 15, seconds: float = 20.0, num_envs: int = 1) -> dict:
    """{part: microseconds per control step of all `num_envs` envs}: substeps, the env
    step without them, controller, observation, rest, total (the parts add up to the total)."""
    env = make_env("monoped", "mc", "nominal", freq=freq, num_envs=num_envs, seed=0)
    base = env.base_env
    action, steps = _standing_action(env), int(round(seconds * freq))
    spent = {}
    timers = [("substeps (mujoco.batch, C)", base.batch, "rollout"), ("env step, all", base, "_step")]
    for t in env.transform.transforms:  # the chain ComposedEnv.step runs, one transform at a time
        timers += [("controller (inverse transforms)", t, "_inv_call"), ("observation (transforms)", t, "_step")]
    for label, owner, name in timers:
        setattr(owner, name, timed(getattr(owner, name), spent, label))  # on this env only
    best = None
    for _ in range(repeats):
        spent.clear()
        total = _time_env(env, action, steps)
        if best is None or total < best["total"]:
            best = {**spent, "total": total}
    us = {k: v / steps * 1e6 for k, v in best.items()}
    parts = {
        "substeps (mujoco.batch, C)": us["substeps (mujoco.batch, C)"],
        "env step, without its substeps": us["env step, all"] - us["substeps (mujoco.batch, C)"],
        "controller (inverse transforms)": us["controller (inverse transforms)"],
        "observation (transforms)": us["observation (transforms)"],
    }
    parts["rest (step call, input clone, loop)"] = us["total"] - sum(parts.values())
    parts["total"] = us["total"]
    return parts


def timed(fn, spent: dict, label: str):
    """fn, adding the seconds of each call to spent[label] (also the packed loop's env-step timer)."""

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[label] = spent.get(label, 0.0) + time.perf_counter() - start

    return wrapper


def format_step_table(parts: dict, freq: int = 3, num_envs: int = 1) -> str:
    total = parts["total"]
    envs = "1 env" if num_envs == 1 else f"{num_envs} envs"
    lines = [
        f"One control step of the composed env at {freq} Hz (monoped MC nominal, {envs}), best 20 s episode",
        "",
        "| part | µs per step | share |",
        "|---|---:|---:|",
    ]
    for k, v in parts.items():
        lines.append(f"| {k} | {v:,.0f} | {v / total:.1%} |")
    return "\n".join(lines)
