"""Speed measurements, side by side in one process on one model (`python -m runners.bench`).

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


# The goals of the env's speed (issue 2): one env at 3 Hz keeps at least this share of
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
        setattr(owner, name, _timed(getattr(owner, name), spent, label))  # on this env only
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


def _timed(fn, spent: dict, label: str):
    def timed(*args, **kwargs):
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[label] = spent.get(label, 0.0) + time.perf_counter() - start

    return timed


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


# ---------------------------------------------------------------------------- train
# `train_benchmark` (`python -m runners.bench train`): the learner on monoped MC at 5 Hz
# (observation 11, action 8), SAC 256 x 256 ReLU, batch 256, as conf/algo/sac.yaml.
#
# (a) gradient updates per second, one contender after the other in each of `repeats`
#     rounds (best round kept), at 1 and 2 torch threads: ours (`sac_update` on a batch
#     sampled from the TorchRL replay buffer, as the training loop does) with the default
#     config (TorchRL's `SACLoss.forward`, fused Adam), ours with `algo.fast_loss=true`
#     (the same losses on plain tensors), and stable-baselines3's
#     `SAC.train` on the same sizes (each of its steps samples its own replay buffer too).
#     Both replay buffers hold the same number of random transitions.
# (b) training frames per second: the loop's inner work as `run_training` does it
#     (TorchRL Collector with our policy, 50 frames per batch, extend the replay buffer,
#     one update per frame), against 1 / (env ms + update ms), where env ms/frame is
#     the same Collector alone and update ms/frame is `sac_update(sac, replay.sample())`
#     alone, interleaved with the loop runs; default algo config (its `num_threads`).

SB3_INSTALL = 'pip install "stable-baselines3>=2.3"  (or pip install -e ".[bench]")'
TRAIN_TASK = ("monoped", "mc", "nominal")
TRAIN_FREQ = 5


def _algo_config(**overrides):
    from omegaconf import OmegaConf

    from muscoord.config import discount, load_group

    algo = load_group("algo", "sac")
    algo.gamma = discount(algo.c_nu, TRAIN_FREQ)  # the ${freq} interpolation, resolved
    return OmegaConf.merge(algo, overrides)


def _random_transitions(n: int, obs_dim: int, action_dim: int, seed: int = 0):
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        "observation": torch.randn(n, obs_dim, generator=g),
        "action": torch.rand(n, action_dim, generator=g) * 2 - 1,
        "next": {
            "observation": torch.randn(n, obs_dim, generator=g),
            "reward": torch.randn(n, 1, generator=g),
            "done": torch.zeros(n, 1, dtype=torch.bool),
            "terminated": torch.zeros(n, 1, dtype=torch.bool),
        },
    }, [n])


def _our_learner(algo, obs_dim, action_dim, fill):
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from muscoord.agent import make_sac

    torch.manual_seed(0)
    sac = make_sac(algo, obs_dim=obs_dim, action_dim=action_dim, gamma=float(algo.gamma), device="cpu")
    replay = TensorDictReplayBuffer(storage=LazyTensorStorage(int(algo.buffer_size)),
                                    batch_size=int(algo.batch_size))
    replay.extend(_random_transitions(fill, obs_dim, action_dim))
    return sac, replay


def _sb3_learner(algo, obs_dim, action_dim, fill):
    """SB3's SAC with our sizes, or None when stable-baselines3 is not installed."""
    try:
        import gymnasium as gym
        import stable_baselines3
        from stable_baselines3.common.logger import Logger
    except ImportError:
        return None

    class Spaces(gym.Env):  # only its spaces are read: train() never steps an env
        observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (action_dim,), np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(obs_dim, np.float32), {}

        def step(self, action):
            return np.zeros(obs_dim, np.float32), 0.0, False, False, {}

    hidden = [int(h) for h in algo.hidden]
    model = stable_baselines3.SAC(
        "MlpPolicy", Spaces(), learning_rate=float(algo.lr), buffer_size=int(algo.buffer_size),
        learning_starts=0, batch_size=int(algo.batch_size), tau=float(algo.tau), gamma=float(algo.gamma),
        ent_coef=f"auto_{float(algo.alpha_init)}", target_entropy="auto",
        policy_kwargs=dict(net_arch=hidden, activation_fn=torch.nn.ReLU), device="cpu", seed=0, verbose=0,
    )
    model.set_logger(Logger(folder=None, output_formats=[]))  # silent; configure() would make a /tmp/SB3-* folder
    rb, data = model.replay_buffer, _random_transitions(fill, obs_dim, action_dim)
    rb.observations[:fill, 0] = data["observation"].numpy()
    rb.next_observations[:fill, 0] = data["next", "observation"].numpy()
    rb.actions[:fill, 0] = data["action"].numpy()
    rb.rewards[:fill, 0] = data["next", "reward"].squeeze(-1).numpy()
    rb.pos = fill
    model.sb3_version = stable_baselines3.__version__
    return model


def _updates_per_second(run, n: int) -> float:
    start = time.perf_counter()
    run(n)
    return n / (time.perf_counter() - start)


def update_benchmark(threads=(1, 2), updates: int = 200, repeats: int = 3, fill: int = 10_000):
    """Rows of {threads, ours (default config: TorchRL SACLoss), reference (algo.fast_loss=true),
    sb3 (None: not installed)}: updates per second."""
    from muscoord.agent import sac_update

    obs_dim, action_dim = 11, 8
    algo = _algo_config()
    saved = torch.get_num_threads()
    rows = []
    try:
        for t in threads:
            torch.set_num_threads(t)
            ours = _our_learner(_algo_config(num_threads=t), obs_dim, action_dim, fill)  # the default
            ref = _our_learner(_algo_config(num_threads=t, fast_loss=True), obs_dim, action_dim, fill)
            sb3 = _sb3_learner(algo, obs_dim, action_dim, fill)

            def ours_run(n, sac=ours[0], replay=ours[1]):
                for _ in range(n):
                    out = sac_update(sac, replay.sample())
                float(out["loss_qvalue"])

            def ref_run(n, sac=ref[0], replay=ref[1]):
                for _ in range(n):
                    out = sac_update(sac, replay.sample())
                float(out["loss_qvalue"])

            contenders = {"ours": ours_run, "reference": ref_run}
            if sb3 is not None:
                contenders["sb3"] = lambda n: sb3.train(gradient_steps=n, batch_size=int(algo.batch_size))
            for run in contenders.values():
                run(10)  # warm-up: lazy allocations, first-call paths
            best = {k: 0.0 for k in contenders}
            for _ in range(repeats):  # interleaved, so all see the same machine load
                for key, run in contenders.items():
                    best[key] = max(best[key], _updates_per_second(run, updates))
            rows.append({"threads": t, "ours": best["ours"], "reference": best["reference"],
                         "sb3": best.get("sb3"), "sb3_version": getattr(sb3, "sb3_version", None)})
    finally:
        torch.set_num_threads(saved)
    return rows


def frames_benchmark(frames: int = 200, repeats: int = 3, warmup: int = 1000, frames_per_batch: int = 50):
    """{threads, env_ms, update_ms, frame_ms, loop_env_ms, loop_update_ms, fps, ideal_fps}.

    env_ms, update_ms: measured apart (best of `repeats`); frame_ms: the loop (best run),
    with loop_env_ms / loop_update_ms the part of it spent collecting / updating (the rest
    is storing batches and the loop itself).
    """
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from muscoord.agent import make_sac, sac_update
    from muscoord.training import REPLAY_KEYS

    algo = _algo_config()
    saved = torch.get_num_threads()
    torch.manual_seed(0)
    env = make_env(*TRAIN_TASK, freq=TRAIN_FREQ, num_envs=1, seed=0)
    obs_dim, action_dim = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
    sac = make_sac(algo, obs_dim=obs_dim, action_dim=action_dim, gamma=float(algo.gamma), device="cpu")
    replay = TensorDictReplayBuffer(storage=LazyTensorStorage(int(algo.buffer_size)),
                                    batch_size=int(algo.batch_size))
    threads = torch.get_num_threads()

    def collector(total, random_frames=0):
        return Collector(env, sac.policy, frames_per_batch=frames_per_batch, total_frames=total,
                         init_random_frames=random_frames, device="cpu", auto_register_policy_transforms=False)

    def store(batch):
        replay.extend(batch.reshape(-1).select(*REPLAY_KEYS))

    def env_only():  # ms per frame of collecting with the policy (stored after the clock)
        c = collector(frames)
        batches, start = [], time.perf_counter()
        for batch in c:
            batches.append(batch)
        elapsed = time.perf_counter() - start
        c.shutdown()
        for batch in batches:
            store(batch)
        return elapsed * 1e3 / frames

    def update_only():  # ms per update, batch sampled as the loop does
        start = time.perf_counter()
        for _ in range(frames):
            out = sac_update(sac, replay.sample())
        float(out["loss_qvalue"])
        return (time.perf_counter() - start) * 1e3 / frames

    def loop():  # ms per frame of collect + store + one update per frame, and its split
        c = collector(frames)
        env_s = update_s = 0.0
        start = tick = time.perf_counter()
        for batch in c:  # the collector steps the env while we wait for the batch
            now = time.perf_counter()
            env_s, tick = env_s + now - tick, now
            store(batch)  # counted in neither: part of the loop's own overhead
            tick = time.perf_counter()
            for _ in range(batch.numel()):
                out = sac_update(sac, replay.sample())
            float(out["loss_qvalue"])
            now = time.perf_counter()
            update_s, tick = update_s + now - tick, now
        c.shutdown()
        total = time.perf_counter() - start
        return total * 1e3 / frames, env_s * 1e3 / frames, update_s * 1e3 / frames

    try:
        c = collector(warmup, random_frames=warmup)  # the random warm-up of a run
        for batch in c:
            store(batch)
        c.shutdown()
        update_only()  # first-call paths
        env_ms = update_ms = float("inf")
        best = (float("inf"),)
        for _ in range(repeats):  # interleaved, so all three see the same machine load
            env_ms = min(env_ms, env_only())
            update_ms = min(update_ms, update_only())
            best = min(best, loop())
    finally:
        torch.set_num_threads(saved)
    frame_ms, loop_env_ms, loop_update_ms = best
    return {"threads": threads, "env_ms": env_ms, "update_ms": update_ms, "frame_ms": frame_ms,
            "loop_env_ms": loop_env_ms, "loop_update_ms": loop_update_ms,
            "fps": 1e3 / frame_ms, "ideal_fps": 1e3 / (env_ms + update_ms)}


def train_benchmark(repeats: int = 3, updates: int = 100, frames: int = 200, threads=(1, 2)) -> dict:
    """{"updates": update_benchmark rows, "frames": frames_benchmark row,
    "packed_updates": packed_update_benchmark rows, "packed_loop": packed_loop_benchmark rows}."""
    return {"updates": update_benchmark(threads=threads, updates=updates, repeats=repeats),
            "frames": frames_benchmark(frames=frames, repeats=repeats),
            "packed_updates": packed_update_benchmark(threads=threads, updates=updates, repeats=repeats),
            "packed_loop": packed_loop_benchmark(threads=threads, frames=frames // 2, repeats=repeats)}


def format_train_table(result) -> str:
    rows, f = result["updates"], result["frames"]
    have_sb3 = all(r["sb3"] is not None for r in rows)
    version = f" {rows[0]['sb3_version']}" if have_sb3 and rows else ""
    lines = [
        f"SAC gradient updates/s: monoped MC {TRAIN_FREQ} Hz (obs 11, action 8), 256x256 ReLU, batch 256, "
        "every update samples its batch from a replay buffer",
        "",
        f"| torch threads | ours, default (TorchRL SACLoss) | ours, algo.fast_loss=true | SB3{version} SAC.train "
        "| default / SB3 | fast_loss / SB3 |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        sb3 = f"{r['sb3']:,.1f}" if r["sb3"] is not None else "skipped"
        vs = f"{r['ours'] / r['sb3']:.2f}x" if r["sb3"] is not None else "-"
        vs_fast = f"{r['reference'] / r['sb3']:.2f}x" if r["sb3"] is not None else "-"
        lines.append(f"| {r['threads']} | {r['ours']:,.1f} | {r['reference']:,.1f} | {sb3} | {vs} | {vs_fast} |")
    if not have_sb3:
        lines += ["", f"SB3 column skipped: stable-baselines3 is not installed; {SB3_INSTALL}"]
    lines += [
        "",
        f"Training frames/s: monoped MC {TRAIN_FREQ} Hz, 1 env, Collector batches of 50, one update per frame, "
        f"{f['threads']} torch thread(s) (algo.num_threads)",
        "",
        "| | env ms/frame | update ms/frame | rest (store, loop) ms/frame | ms/frame | frames/s |",
        "|---|---:|---:|---:|---:|---:|",
        f"| env and update timed apart: 1/(env+update) | {f['env_ms']:.2f} | {f['update_ms']:.2f} | | "
        f"{f['env_ms'] + f['update_ms']:.2f} | {f['ideal_fps']:.1f} |",
        f"| training loop, measured | {f['loop_env_ms']:.2f} | {f['loop_update_ms']:.2f} | "
        f"{f['frame_ms'] - f['loop_env_ms'] - f['loop_update_ms']:.2f} | {f['frame_ms']:.2f} | {f['fps']:.1f} |",
        "",
        f"measured / (1/(env+update)) = {f['fps'] / f['ideal_fps']:.2f}",
    ]
    if "packed_updates" in result:
        lines += ["", format_packed_updates_table(result["packed_updates"])]
    if "packed_loop" in result:
        lines += ["", format_packed_loop_table(result["packed_loop"])]
    return "\n".join(lines)


# ---------------------------------------------------------------------------- packed
# The packed learner (muscoord/packed_sac.py, issue 12): K SAC learners in one process,
# their layers stacked as batched matmuls, in fp32 or bf16 autocast.
#
# (c) learner-updates/s: per round, at each thread count, stable-baselines3's `SAC.train`
#     and a `PackedSAC` of K in {1, 5} x {fp32, bf16}, each sampling its batches from its
#     own replay (PackedReplay, 10k random rows per member), one after the other: the
#     ratios to SB3 are taken within a round (the VM's drift lands on all alike), then the
#     median over rounds; updates/s per learner = K x updates/s of the pack.
# (d) the packed training loop at 5 Hz: one `LeggedEnv` of num_envs = K (monoped MC
#     nominal), each step: act (stochastic), env step (and reset of the envs done),
#     PackedReplay.extend, one update of every member from PackedReplay.sample, after a
#     uniform-random warm-up. wall ms per learner-frame = wall ms per step / K; core-ms per
#     learner-frame = wall ms x cores used / K, cores used = max(torch threads, the env's
#     mujoco threads). All (K, precision, threads) take turns, `frames` steps each per round,
#     those of one thread count together (switching OpenMP's thread count per turn slowed
#     the turns after it); the best round of each is kept.

PACKED_SIZES = (1, 5)
PACKED_PRECISIONS = ("fp32", "bf16")
PACKED_FIELDS = ("observation", "action", "reward", "next_observation", "terminated")
# The goals of issue 12: a pack of 5 learners, per learner, at least this many times SB3's
# updates/s, and at most this many core-ms per learner-frame in the 5 Hz loop.
PACKED_UPDATES_GOAL = (5, 3.0)  # (K, x SB3)
PACKED_FRAME_GOAL = (5, 8.0)  # (K, core-ms per learner-frame)


def _packed_learner(algo, K: int, precision: str, obs_dim: int, action_dim: int, fill: int, capacity: int):
    """A PackedSAC of seeds 0..K-1 and its PackedReplay, each member's replay holding `fill`
    random transitions (the same as the other contenders')."""
    from muscoord.packed_sac import PackedReplay, PackedSAC

    seeds = list(range(K))
    sac = PackedSAC(algo, seeds=seeds, obs_dim=obs_dim, action_dim=action_dim, gamma=float(algo.gamma),
                    device="cpu", precision=precision)
    shapes = {"observation": (obs_dim,), "action": (action_dim,), "reward": (1,),
              "next_observation": (obs_dim,), "terminated": (1,)}
    replay = PackedReplay(capacity, seeds=seeds, fields=shapes)
    if fill:
        data = _random_transitions(fill, obs_dim, action_dim)
        rows = {"observation": data["observation"], "action": data["action"], "reward": data["next", "reward"],
                "next_observation": data["next", "observation"], "terminated": data["next", "terminated"].float()}
        replay.extend({k: v.expand(K, *v.shape) for k, v in rows.items()})
    return sac, replay


def packed_update_benchmark(threads=(1, 2), sizes=PACKED_SIZES, precisions=PACKED_PRECISIONS, updates: int = 100,
                            repeats: int = 3, fill: int = 10_000, **algo_overrides):
    """Rows of {threads, contender ("sb3" or "K=<k> <precision>"), K, precision, per_learner
    (best round's learner-updates/s), vs_sb3, vs_sb3_low, vs_sb3_high (median, smallest,
    largest over rounds of per_learner / SB3's in the same round; None without SB3)}."""
    obs_dim, action_dim = 11, 8
    algo = _algo_config(**algo_overrides)
    batch = int(algo.batch_size)
    saved = torch.get_num_threads()
    rows = []
    try:
        for t in threads:
            torch.set_num_threads(t)
            contenders = {}  # name -> (run(n), K, precision)
            sb3 = _sb3_learner(algo, obs_dim, action_dim, fill)
            if sb3 is not None:
                contenders["sb3"] = (lambda n, m=sb3: m.train(gradient_steps=n, batch_size=batch), 1, None)
            for K in sizes:
                for precision in precisions:
                    sac, replay = _packed_learner(algo, K, precision, obs_dim, action_dim, fill, capacity=fill)

                    def run(n, sac=sac, replay=replay):
                        for _ in range(n):
                            out = sac.update(replay.sample(batch))
                        float(out["loss_qvalue"][0])

                    contenders[f"K={K} {precision}"] = (run, K, precision)
            for run, _, _ in contenders.values():
                run(5)  # warm-up: lazy allocations, first-call paths
            rates = {name: [] for name in contenders}  # learner-updates/s per round
            for _ in range(repeats):
                for name, (run, K, _) in contenders.items():
                    rates[name].append(K * _updates_per_second(run, updates))
            for name, (_, K, precision) in contenders.items():
                r = np.asarray(rates[name])
                vs = r / np.asarray(rates["sb3"]) if sb3 is not None else None
                rows.append({"threads": t, "contender": name, "K": K, "precision": precision,
                             "hidden": [int(h) for h in algo.hidden], "batch_size": batch, "per_learner": float(r.max()),
                             "vs_sb3": float(np.median(vs)) if vs is not None else None,
                             "vs_sb3_low": float(vs.min()) if vs is not None else None,
                             "vs_sb3_high": float(vs.max()) if vs is not None else None})
    finally:
        torch.set_num_threads(saved)
    return rows


def packed_loop_benchmark(threads=(1, 2), sizes=PACKED_SIZES, precisions=PACKED_PRECISIONS, frames: int = 100,
                          repeats: int = 3, warmup: int = 300, **algo_overrides):
    """Rows of {K, precision, threads, cores, wall_ms, core_ms, env_ms} per (K, precision, torch
    threads): wall_ms and core_ms per learner-frame of the packed loop, and env_ms the wall ms
    per learner-frame of it spent in the env step (best round)."""
    algo = _algo_config(**algo_overrides)
    batch = int(algo.batch_size)
    saved = torch.get_num_threads()
    cells = []
    try:
        envs = {K: make_env(*TRAIN_TASK, freq=TRAIN_FREQ, num_envs=K, seed=0) for K in sizes}
        for K, env in envs.items():
            obs_dim, action_dim = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
            for precision in precisions:
                sac, replay = _packed_learner(algo, K, precision, obs_dim, action_dim, fill=0,
                                              capacity=warmup + (repeats + 1) * len(threads) * frames)
                loop = _PackedLoop(env, sac, replay, batch)
                loop.run(warmup, mode="random", learn=False)
                for t in threads:
                    cells.append({"K": K, "precision": precision, "threads": t, "loop": loop,
                                  "cores": max(t, env.base_env.batch.nthread), "best": (float("inf"), 0.0)})
        cells.sort(key=lambda c: threads.index(c["threads"]))  # one thread-count switch per round, not one per cell
        for c in cells:  # untimed: first-call paths at this thread count
            torch.set_num_threads(c["threads"])
            c["loop"].run(2)
        for _ in range(repeats):
            for c in cells:
                torch.set_num_threads(c["threads"])
                start = time.perf_counter()
                env_s = c["loop"].run(frames)
                c["best"] = min(c["best"], ((time.perf_counter() - start) * 1e3 / frames, env_s * 1e3 / frames))
    finally:
        torch.set_num_threads(saved)
    return [{"K": c["K"], "precision": c["precision"], "threads": c["threads"], "cores": c["cores"],
             "wall_ms": c["best"][0] / c["K"], "core_ms": c["best"][0] * c["cores"] / c["K"],
             "env_ms": c["best"][1] / c["K"]} for c in cells]


class _PackedLoop:
    """The packed training loop's inner work: act, env step (resetting the envs done), store
    the K transitions, one update of every member."""

    def __init__(self, env, sac, replay, batch_size: int):
        self.env, self.sac, self.replay, self.batch_size = env, sac, replay, batch_size
        env.set_seed(0)
        self.td = env.reset()

    def run(self, steps: int, mode: str = "stochastic", learn: bool = True) -> float:
        """Run `steps` steps; returns the seconds spent in the env step."""
        env, sac, replay, td = self.env, self.sac, self.replay, self.td
        env_s, clock = 0.0, time.perf_counter
        for _ in range(steps):
            obs = td["observation"]  # [K, obs]
            action = sac.act(obs.unsqueeze(1), mode).squeeze(1)  # [K, d_a]
            td["action"] = action
            start = clock()
            out, td = env.step_and_maybe_reset(td)
            env_s += clock() - start
            nxt = out["next"]
            replay.extend({"observation": obs.unsqueeze(1), "action": action.unsqueeze(1),
                           "reward": nxt["reward"].unsqueeze(1), "next_observation": nxt["observation"].unsqueeze(1),
                           "terminated": nxt["terminated"].unsqueeze(1).float()})
            if learn:
                sac.update(replay.sample(self.batch_size))
        self.td = td
        return env_s


def _threads(t: int) -> str:
    return f"{t} torch thread{'s' if t != 1 else ''}"


def format_packed_updates_table(rows) -> str:
    sizes = "x".join(map(str, rows[0]["hidden"])) if rows else "?"
    batch = rows[0]["batch_size"] if rows else "?"
    lines = [
        f"Packed SAC (muscoord/packed_sac.py), learner-updates/s: obs 11, action 8, {sizes} ReLU, batch {batch}, "
        "K learners stacked, every update samples each member's batch from its own replay; "
        "vs SB3: median over rounds of the ratio within a round",
        "",
        "| torch threads | contender | learner-updates/s (per learner) | vs SB3 | vs SB3, rounds' range |",
        "|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        name = "SB3 SAC.train" if r["contender"] == "sb3" else f"packed {r['contender']}"
        vs = f"{r['vs_sb3']:.2f}x" if r["vs_sb3"] is not None else "-"
        span = f"{r['vs_sb3_low']:.2f}–{r['vs_sb3_high']:.2f}" if r["vs_sb3"] is not None else "-"
        lines.append(f"| {r['threads']} | {name} | {r['per_learner']:,.1f} | {vs} | {span} |")
    if not any(r["contender"] == "sb3" for r in rows):
        lines += ["", f"SB3 skipped: stable-baselines3 is not installed; {SB3_INSTALL}"]
    return "\n".join(lines)


def format_packed_loop_table(rows) -> str:
    lines = [
        f"Packed training loop, monoped MC {TRAIN_FREQ} Hz nominal, one LeggedEnv of num_envs = K: act, env step, "
        "replay extend, one update of every member per step (best round)",
        "",
        "| K | precision | torch threads | cores used | wall ms per learner-frame | of it, env step "
        "| core-ms per learner-frame |",
        "|---:|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['K']} | {r['precision']} | {r['threads']} | {r['cores']} | "
                     f"{r['wall_ms']:.2f} | {r['env_ms']:.2f} | {r['core_ms']:.2f} |")
    return "\n".join(lines)


def format_train_goals(result, steal: float | None = None, load: float | None = None, cores: int | None = None) -> str:
    """The goal lines of `bench train` (issue 12), one per precision: the best thread count's
    updates/s per learner vs SB3 and core-ms per learner-frame for a pack of 5; with `steal`
    above BUSY_STEAL, or the 1-minute load average `load` above `cores`, a line that the
    machine was busy."""
    lines = []
    k, goal = PACKED_UPDATES_GOAL
    for precision in PACKED_PRECISIONS:
        rows = [r for r in result.get("packed_updates", []) if r["K"] == k and r["precision"] == precision]
        if not rows:
            continue
        what = f"goal: packed {k} learners, updates/s per learner vs SB3 >= {goal:g}x"
        if rows[0]["vs_sb3"] is None:
            lines.append(f"{what} ({precision}): skipped, stable-baselines3 is not installed (missed)")
            continue
        best = max(rows, key=lambda r: r["vs_sb3"])
        verdict = "met" if best["vs_sb3"] >= goal else "missed"
        lines.append(f"{what} ({precision}, {_threads(best['threads'])}): {best['vs_sb3']:.2f}x ({verdict})")
    k, goal = PACKED_FRAME_GOAL
    for precision in PACKED_PRECISIONS:
        rows = [r for r in result.get("packed_loop", []) if r["K"] == k and r["precision"] == precision]
        if not rows:
            continue
        best = min(rows, key=lambda r: r["core_ms"])
        verdict = "met" if best["core_ms"] <= goal else "missed"
        lines.append(f"goal: packed {k} learners, core-ms per learner-frame at {TRAIN_FREQ} Hz <= {goal:g} "
                     f"({precision}, {_threads(best['threads'])}, {best['cores']} cores): "
                     f"{best['core_ms']:.2f} ({verdict})")
    if steal is not None and steal > BUSY_STEAL:
        lines.append(f"the host was busy ({steal:.1%} CPU steal): every figure reads slow, the ratios less so")
    if load is not None and cores and load > cores:
        lines.append(f"other processes shared the CPUs (load average {load:.1f} on {cores} cores, which steal does "
                     "not see): every figure reads slow and the 2-thread rows far slower (OpenMP's threads wait)")
    return "\n".join(lines)
