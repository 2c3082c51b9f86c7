"""The learners' speed (`python -m runners.bench train`): monoped MC at 5 Hz (observation 11,
action 8), SAC 256 x 256 ReLU, batch 256, as conf/algo/sac.yaml.

(a) `update_benchmark`: gradient updates per second, one contender after the other in each
    of `repeats` rounds (best round kept), at 1 and 2 torch threads: the TorchRL SACLoss
    reference learner (muscoord.bench.torchrl_sac: `sac_update` on a batch sampled from a
    TorchRL replay buffer) with its default config (TorchRL's `SACLoss.forward`, fused
    Adam) and with `algo.fast_loss=true` (the same losses on plain tensors), and
    stable-baselines3's `SAC.train` on the same sizes (each of its steps samples its own
    replay buffer too). Both replay buffers hold the same number of random transitions.
(b) `packed_update_benchmark`: the packed learner (muscoord/packed_sac.py), K SAC
    learners in one process, their layers stacked as batched matmuls, in fp32 or bf16
    autocast. Per round, at each thread count, SB3's `SAC.train` and a `PackedSAC` of K in
    {1, 5} x {fp32, bf16}, each sampling its batches from its own replay (PackedReplay, 10k
    random rows per member), one after the other: the ratios to SB3 are taken within a
    round (the VM's drift lands on all alike), then the median over rounds. Learner-updates/s
    = K x updates/s of the pack: all K learners' updates together.
(c) `packed_loop_benchmark`: the training loop itself, muscoord.learners.packed, at 5 Hz.
    A real pack per (K, precision, threads) (`packed.build_pack` of the composed training
    config at that torch thread count, so its envs step on as many threads, at most K:
    monoped MC nominal, logger=none, progress=false; K members seeds 0..K-1, each a `Member` record of a folder
    in a temporary directory), its uniform-random warm-up through `packed.step`, then rounds
    of what `packed.loop` does per block with frames_per_batch=1: `packed.step` (act, env
    step and reset of the envs done, store) and `packed.learn` (one update of every member),
    the losses handed to each member's record. Counted: act + env step + store + one update
    of every member. Not counted: metrics rows (`after_step`), evaluations, checkpoints, the
    progress bar. The env step is `pack.env.step_and_maybe_reset`, timed by a wrapper.
    Wall ms per learner-frame = wall ms per step / K; core-ms per learner-frame = wall ms x
    cores used / K, cores used = max(torch threads, the env's mujoco threads). All (K,
    precision, threads) take turns, `frames` steps each per round, those of one thread count
    together (switching OpenMP's thread count per turn slowed the turns after it); the best
    round of each is kept.
"""

from __future__ import annotations

import copy
import logging
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from muscoord.bench.env import timed
from muscoord.bench.torchrl_sac import make_sac, sac_update
from muscoord.bookkeeping import TRAINING, metric_columns
from muscoord.config import CONF_DIR, discount, load_group
from muscoord.evaluation import upper_bound
from muscoord.learners import packed
from muscoord.metrics import MetricsFile
from muscoord.packed_sac import PackedSAC
from muscoord.packing import member_config
from muscoord.replay import PackedReplay
from muscoord.rundir import METRICS, RunFolder

SB3_INSTALL = 'pip install "stable-baselines3>=2.3"  (or pip install -e ".[bench]")'
TRAIN_TASK = ("monoped", "mc", "nominal")
TRAIN_FREQ = 5
PACKED_SIZES = (1, 5)
PACKED_PRECISIONS = ("fp32", "bf16")
BENCH_LOG = "muscoord.bench"  # the bench pack's members log under BENCH_LOG.seed<s>, into no run's train.log


def _algo_config(**overrides):
    algo = load_group("algo", "sac")
    algo.gamma = discount(algo.c_nu, TRAIN_FREQ)  # the ${freq} interpolation, resolved
    return OmegaConf.merge(algo, overrides)


def _random_transitions(n: int, obs_dim: int, action_dim: int, seed: int = 0):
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
    """Rows of {threads, ours (the TorchRL reference learner's default config: TorchRL SACLoss),
    reference (algo.fast_loss=true), sb3 (None: not installed)}: updates per second."""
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


# ---------------------------------------------------------------------------- packed updates
def _packed_learner(algo, K: int, precision: str, obs_dim: int, action_dim: int, fill: int, capacity: int):
    """A PackedSAC of seeds 0..K-1 and its PackedReplay, each member's replay holding `fill`
    random transitions (the same as the other contenders')."""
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
    (best round's learner-updates/s: K x the pack's updates/s, all K learners' updates
    together), vs_sb3, vs_sb3_low, vs_sb3_high (median, smallest, largest over rounds of
    learner-updates/s / SB3's in the same round; None without SB3), hidden, batch_size}."""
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


# ---------------------------------------------------------------------------- the packed loop
def train_config(warmup: int, total_frames: int, **algo_overrides):
    """The training config the loop benchmark's packs are built from: conf/config.yaml composed
    as `python -m runners.train task=monoped controller=mc obs=nominal freq=5 logger=none
    progress=false` composes it, with algo.warmup_frames, total_frames and the algo overrides."""
    task, controller, obs = TRAIN_TASK
    overrides = [f"task={task}", f"controller={controller}", f"obs={obs}", f"freq={TRAIN_FREQ}", "logger=none",
                 "progress=false", f"algo.warmup_frames={int(warmup)}", f"total_frames={int(total_frames)}"]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    for key, value in algo_overrides.items():
        OmegaConf.update(cfg, f"algo.{key}", value, merge=False)
    return cfg


class _PackRun:
    """A real pack of seeds 0..K-1 (`packed.build_pack`, `packed.Pack`, a `packed.Member` per
    seed with its folder under `root`), its env's `step_and_maybe_reset` timed, and the loop's
    root tensordict between calls of `run`."""

    def __init__(self, cfg, K: int, root: Path):
        seeds = list(range(K))
        env, eval_env, sac, replay, mirror = packed.build_pack(cfg, seeds, "cpu")
        base = env.base_env
        terms = list(base.term_names)
        bound = upper_bound(base.control_hz, float(cfg.task.episode_seconds), float(cfg.task.target_velocity))
        members = []
        for k, seed in enumerate(seeds):
            run_dir = Path(root) / f"K{K}-{cfg.algo.precision}" / f"seed{seed}"
            run_dir.mkdir(parents=True)
            folder = RunFolder(seed=seed, cfg=member_config(cfg, seed), run_dir=run_dir,
                               log=logging.getLogger(f"{BENCH_LOG}.seed{seed}"), fresh=True)
            members.append(packed.Member(folder=folder, metrics=MetricsFile(run_dir / METRICS, metric_columns(terms)),
                                         bound=bound, index=k))
        self.pack = packed.Pack(cfg=cfg, members=members, env=env, eval_env=eval_env, sac=sac, replay=replay,
                                mirror=mirror, bound=bound, body_mass=float(base.body.model.body_mass.sum()),
                                terms=terms)
        self.spent = {}
        env.step_and_maybe_reset = timed(env.step_and_maybe_reset, self.spent, "env")  # this env only
        self.K, self.env_threads = K, int(base.batch.nthread)
        self.warmup, self.batch_size = int(cfg.algo.warmup_frames), int(cfg.algo.batch_size)
        self.td = env.reset()  # as packed.loop starts

    def run(self, steps: int) -> tuple[float, float]:
        """`steps` blocks of `packed.loop` with frames_per_batch=1 (one step, then one update of
        every member past its warm-up), without its rows, evaluations and checkpoints:
        (wall seconds, of them in the env step)."""
        pack, td, warmup, batch_size = self.pack, self.td, self.warmup, self.batch_size
        self.spent.clear()
        start = time.perf_counter()
        for _ in range(steps):
            stepping = pack.training()
            td = packed.step(pack, td, stepping)
            learners = [s and m.state == TRAINING and m.frames > warmup for s, m in zip(stepping, pack.members)]
            if any(learners):
                for m, losses in zip(pack.members, packed.learn(pack.sac, pack.replay, batch_size, learners)):
                    if losses is not None:
                        m.record_losses(losses)
        wall = time.perf_counter() - start
        self.td = td
        return wall, self.spent.get("env", 0.0)


def packed_loop_benchmark(threads=(1, 2), sizes=PACKED_SIZES, precisions=PACKED_PRECISIONS, frames: int = 100,
                          repeats: int = 3, warmup: int = 300, **algo_overrides):
    """Rows of {K, precision, threads, cores, wall_ms, core_ms, env_ms, env_core_ms, hidden,
    batch_size, obs_dim, action_dim} per (K, precision, torch threads): wall_ms and core_ms
    per learner-frame of the packed training loop (act + env step + store + one update of
    every member; no metrics rows, evaluations or checkpoints), env_ms the wall ms per
    learner-frame of it spent in the env step and env_core_ms that x cores (best round).
    Each (K, precision, threads) is one pack, built at its torch thread count (its envs'
    substeps on as many threads, at most K: `packed.build_pack`) and warmed up for `warmup`
    frames (uniform random actions, no updates)."""
    threads = tuple(threads)
    saved = torch.get_num_threads()
    steps = warmup + 2 + repeats * frames  # every frame a pack steps
    base_cfg = train_config(warmup, total_frames=steps + 1, **algo_overrides)  # +1: still training at the end
    cells = []
    try:
        with tempfile.TemporaryDirectory(prefix="muscoord-bench-") as root:
            for K in sizes:
                for precision in precisions:
                    for t in threads:  # a pack per thread count: its envs step on as many threads as torch has
                        torch.set_num_threads(t)
                        cfg = copy.deepcopy(base_cfg)
                        cfg.algo.precision = precision
                        run = _PackRun(cfg, K, Path(root) / f"threads{t}")
                        run.run(warmup)  # uniform random actions (frames < warmup_frames), no update yet
                        cells.append({"K": K, "precision": precision, "threads": t, "run": run,
                                      "cores": max(t, run.env_threads), "best": (float("inf"), 0.0)})
            cells.sort(key=lambda c: threads.index(c["threads"]))  # one thread-count switch per round, not one per cell
            for c in cells:  # untimed: first-call paths at this thread count
                torch.set_num_threads(c["threads"])
                c["run"].run(2)
            for _ in range(repeats):
                for c in cells:
                    torch.set_num_threads(c["threads"])
                    wall, env_s = c["run"].run(frames)
                    c["best"] = min(c["best"], (wall * 1e3 / frames, env_s * 1e3 / frames))
    finally:
        torch.set_num_threads(saved)
    rows = []
    for c in cells:
        step_ms, env_ms = c["best"]
        sac = c["run"].pack.sac
        rows.append({"K": c["K"], "precision": c["precision"], "threads": c["threads"], "cores": c["cores"],
                     "wall_ms": step_ms / c["K"], "core_ms": step_ms * c["cores"] / c["K"],
                     "env_ms": env_ms / c["K"], "env_core_ms": env_ms * c["cores"] / c["K"],
                     "hidden": list(sac.hidden), "batch_size": c["run"].batch_size,
                     "obs_dim": sac.obs_dim, "action_dim": sac.action_dim})
    return rows


def train_benchmark(repeats: int = 3, updates: int = 100, frames: int = 100, threads=(1, 2),
                    precisions=PACKED_PRECISIONS) -> dict:
    """{"updates": update_benchmark rows, "packed_updates": packed_update_benchmark rows,
    "packed_loop": packed_loop_benchmark rows} (the packed ones in `precisions`)."""
    return {"updates": update_benchmark(threads=threads, updates=updates, repeats=repeats),
            "packed_updates": packed_update_benchmark(threads=threads, updates=updates, repeats=repeats,
                                                      precisions=precisions),
            "packed_loop": packed_loop_benchmark(threads=threads, frames=frames, repeats=repeats,
                                                 precisions=precisions)}
