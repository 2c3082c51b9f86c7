"""Where a packed training step's time goes (`python -m runners.bench profile`).

Two parts, both of the code training runs (monoped MC at 5 Hz nominal, the bench's sizes):

(a) `profile_update`: `PackedSAC.update` on batches from `PackedReplay.sample`, as
    `learners.packed.learn` calls them, under `torch.profiler` (CPU). Every aten op's self
    time goes to one category (`CATEGORIES`, by op name; a `copy_` inside `baddbmm` is the
    bias broadcast it starts with); "Python, dispatch, autograd engine" is the profiled wall
    time less all ops' self time. The profiler adds its own cost per op, so the same updates
    are also timed without it (`wall_ms`), and the matmuls' FLOP-derived limit stands beside
    them: the update's GFLOP (muscoord.bench.machine) at the measured matmul peak.
(b) `profile_step`: the training loop's blocks of a real pack (bench.learners' `_PackRun`:
    `learners.packed.step`, then `learners.packed.learn`), its parts timed by wrappers:
    acting (the policy's forward and noise), the physics (`mujoco.batch` rollout, C), the
    rest of the env step (controller, observation, rewards, resets, TensorDict), storing
    (`PackedReplay.extend`), the update, and the rest (bookkeeping per member).
"""

from __future__ import annotations

import tempfile
import time
from collections import defaultdict
from pathlib import Path

from torch.profiler import ProfilerActivity, profile

from muscoord.bench import machine
from muscoord.bench.env import timed
from muscoord.bench.learners import _algo_config, _packed_learner, _PackRun, train_config
from muscoord.learners import packed
from muscoord.threads import torch_threads

MATMUL_OPS = {"aten::bmm", "aten::baddbmm", "aten::mm", "aten::addmm", "aten::matmul"}
RANDOM_OPS = {"aten::normal_", "aten::randint", "aten::random_", "aten::uniform_", "aten::randn", "aten::rand"}
OPTIMIZER_OPS = {"aten::_fused_adam_", "aten::_foreach_lerp_", "aten::lerp_"}
GATHER_OPS = {"aten::index_select", "aten::index_copy_"}
CATEGORIES = ("matmuls (bmm, baddbmm)", "bias broadcast (the copy baddbmm starts with)",
              "elementwise and reductions, forward and backward", "optimizer (fused Adam, target lerp)",
              "random draws (policy noise, replay indices)", "replay gather (index_select)",
              "Python, dispatch, autograd engine")


def _category(event) -> str:
    name = event.name
    if name in MATMUL_OPS:
        return CATEGORIES[0]
    if name == "aten::copy_" and event.cpu_parent is not None and event.cpu_parent.name == "aten::baddbmm":
        return CATEGORIES[1]
    if name in OPTIMIZER_OPS:
        return CATEGORIES[3]
    if name in RANDOM_OPS:
        return CATEGORIES[4]
    if name in GATHER_OPS:
        return CATEGORIES[5]
    return CATEGORIES[2]


def profile_update(K: int = 5, precision: str = "fp32", threads: int = 1, updates: int = 30,
                   fill: int = 10_000, peaks: dict | None = None, **algo_overrides) -> dict:
    """{"parts": {category: ms per update, profiled}, "profiled_ms", "wall_ms" (the same
    updates without the profiler, best of 3 rounds), "matmul_limit_ms" (the update's GFLOP at
    the per-core matmul peak x threads; None without `peaks`), K, precision, threads}."""
    algo = _algo_config(**algo_overrides)
    sac, replay = _packed_learner(algo, K, precision, machine.OBS_DIM, machine.ACTION_DIM, fill, capacity=fill)
    batch = int(algo.batch_size)
    with torch_threads(threads):
        for _ in range(5):  # first-call paths
            sac.update(replay.sample(batch))
        wall = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            for _ in range(updates):
                out = sac.update(replay.sample(batch))
            float(out["loss_qvalue"][0])
            wall = min(wall, (time.perf_counter() - start) / updates)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            start = time.perf_counter()
            for _ in range(updates):
                sac.update(replay.sample(batch))
            profiled = (time.perf_counter() - start) / updates
    parts = defaultdict(float)
    for event in prof.events():
        parts[_category(event)] += event.self_cpu_time_total / 1e3 / updates  # us -> ms per update
    ops = sum(parts.values())
    parts = {c: parts.get(c, 0.0) for c in CATEGORIES[:-1]}
    parts[CATEGORIES[-1]] = max(0.0, profiled * 1e3 - ops)
    core = machine.per_core_peak(peaks, precision)
    gflop = machine.update_gflop([int(h) for h in algo.hidden], batch)
    limit = None if core is None else K * gflop / (core * threads) * 1e3
    return {"parts": parts, "profiled_ms": profiled * 1e3, "wall_ms": wall * 1e3, "matmul_limit_ms": limit,
            "K": K, "precision": precision, "threads": threads}


STEP_PARTS = ("act (policy forward, noise)", "physics (mujoco.batch rollout, C)",
              "env step without its physics (controller, observation, rewards, resets, TensorDict)",
              "store (PackedReplay.extend)", "update (packed.learn: sample, PackedSAC.update, losses to floats)",
              "rest (action mask, per-member bookkeeping, the loss records)")


def profile_step(K: int = 5, threads: int = 1, frames: int = 100, warmup: int = 300, **algo_overrides) -> dict:
    """{"parts": {STEP_PARTS: ms per pack step}, "total_ms", K, threads, "env_threads"}: blocks
    of the training loop as the loop benchmark runs them (`learners.packed.step`, then
    `learners.packed.learn` of every member), past a warm-up of `warmup` frames, each part
    timed by a wrapper; best of 3 rounds of `frames` steps."""
    cfg = train_config(warmup=warmup, total_frames=warmup + 4 * frames + 3, **algo_overrides)
    originals = packed.actions, packed.learn
    try:
        with torch_threads(threads), tempfile.TemporaryDirectory(prefix="muscoord-profile-") as root:
            run = _PackRun(cfg, K, Path(root))
            pack, spent = run.pack, run.spent  # run.spent["env"]: the env step (its wrapper)
            base = pack.env.base_env
            base.batch.rollout = timed(base.batch.rollout, spent, "physics")
            pack.replay.extend = timed(pack.replay.extend, spent, "store")
            packed.actions = timed(originals[0], spent, "act")  # looked up by packed.step at each call
            packed.learn = timed(originals[1], spent, "learn")  # and by the bench's block
            run.run(warmup + 2)
            best = None
            for _ in range(3):
                spent.clear()
                start = time.perf_counter()
                run.run(frames)
                total = time.perf_counter() - start
                parts = {STEP_PARTS[0]: spent["act"], STEP_PARTS[1]: spent["physics"],
                         STEP_PARTS[2]: spent["env"] - spent["physics"], STEP_PARTS[3]: spent["store"],
                         STEP_PARTS[4]: spent["learn"]}
                parts[STEP_PARTS[5]] = max(0.0, total - sum(parts.values()))
                parts = {k: v / frames * 1e3 for k, v in parts.items()}
                if best is None or sum(parts.values()) < sum(best.values()):
                    best = parts
            env_threads = run.env_threads
    finally:
        packed.actions, packed.learn = originals
    return {"parts": best, "total_ms": sum(best.values()), "K": K, "threads": threads, "env_threads": env_threads}


def format_profile(update: dict, step: dict, cpu_line: str) -> str:
    """The two tables of `bench profile` (markdown), the CPU named above them."""
    K, t = update["K"], update["threads"]
    limit = update["matmul_limit_ms"]
    lines = [cpu_line, "",
             f"Packed update, K={K} {update['precision']}, {t} torch thread{'s' if t != 1 else ''}: "
             f"{update['wall_ms']:.1f} ms per update without the profiler ({K * 1e3 / update['wall_ms']:.1f} "
             f"learner-updates/s), {update['profiled_ms']:.1f} ms under it",
             "",
             "| part | ms per update, profiled | share | FLOP-derived limit |",
             "|---|---:|---:|---:|"]
    for name, ms in update["parts"].items():
        extra = f"{limit:.1f} ms at the matmul peak" if name == CATEGORIES[0] and limit is not None else ""
        lines.append(f"| {name} | {ms:.2f} | {ms / update['profiled_ms']:.0%} | {extra} |")
    total = step["total_ms"]
    lines += ["", f"Packed loop (learners.packed.step, then learn), K={step['K']} envs, {step['threads']} torch "
              f"thread{'s' if step['threads'] != 1 else ''}, mujoco.batch on {step['env_threads']} threads: "
              f"{total:.2f} ms per step and update, {total / step['K']:.2f} ms per learner-frame",
              "", "| part | ms per step | share |", "|---|---:|---:|"]
    for name, ms in step["parts"].items():
        lines.append(f"| {name} | {ms:.2f} | {ms / total:.0%} |")
    return "\n".join(lines)
