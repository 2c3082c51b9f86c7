"""The tables and goal lines of `python -m runners.bench train` (muscoord.bench.learners' rows).

Every packed figure stands beside its FLOP-derived limit (muscoord.bench.machine): the
learner-updates/s the matmul peak allows, and the core-ms per learner-frame the loop would
take if its update ran at that peak, its env step as measured. The goals (docs/benchmarks.md, The goal lines) are
ratios to that limit, the machine's own, so they carry from one CPU to the next: five packed
learners' core-ms per learner-frame at most FRAME_GOALS x its limit, fp32 everywhere and bf16
where the CPU's bf16 is native. The ratio to SB3 (whose own share of the peak depends on the
CPU) stays in the packed learner's table as a reading, not a goal.
"""

from __future__ import annotations

from muscoord.bench import machine
from muscoord.bench.env import BUSY_STEAL
from muscoord.bench.learners import PACKED_PRECISIONS, SB3_INSTALL, TRAIN_FREQ
from muscoord.hardware import FAST_BF16

GOAL_K = 5  # the goals are about a pack of this many learners
FRAME_GOALS = {"fp32": 1.3, "bf16": 1.5}  # core-ms per learner-frame / its limit: at most


def _threads(t: int) -> str:
    return f"{t} torch thread{'s' if t != 1 else ''}"


def _gflop(row) -> float:
    """GFLOP of one update at the row's sizes (the bench's: machine.SAC_UPDATE_GFLOP)."""
    return machine.update_gflop(row.get("hidden", machine.HIDDEN), row.get("batch_size", machine.BATCH),
                                row.get("obs_dim", machine.OBS_DIM), row.get("action_dim", machine.ACTION_DIM))


def updates_limit(row, peaks) -> float | None:
    """The row's learner-updates/s at the matmul peak (SB3's: fp32), None without peaks."""
    return machine.updates_limit(peaks, row.get("precision") or "fp32", row["threads"], _gflop(row))


def frame_limit(row, peaks) -> float | None:
    """The loop row's core-ms per learner-frame with its update at the matmul peak, None without peaks."""
    return machine.frame_limit(peaks, row["precision"], row["threads"], row["env_core_ms"], _gflop(row))


def format_train_table(result) -> str:
    rows = result["updates"]
    have_sb3 = all(r["sb3"] is not None for r in rows)
    version = f" {rows[0]['sb3_version']}" if have_sb3 and rows else ""
    lines = [
        f"SAC gradient updates/s, the TorchRL SACLoss reference learner (muscoord.bench.torchrl_sac) vs SB3: "
        f"monoped MC {TRAIN_FREQ} Hz (obs 11, action 8), 256x256 ReLU, batch 256, "
        "every update samples its batch from a replay buffer",
        "",
        f"| torch threads | TorchRL SACLoss, default | same losses, algo.fast_loss=true | SB3{version} SAC.train "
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
    peaks = result.get("peaks")
    if "packed_updates" in result:
        lines += ["", format_packed_updates_table(result["packed_updates"], peaks)]
    if "packed_loop" in result:
        lines += ["", format_packed_loop_table(result["packed_loop"], peaks)]
    return "\n".join(lines)


def _limit_cells(measured: float, limit: float | None, digits: str) -> str:
    if limit is None:
        return "- | -"
    return f"{limit:{digits}} | {measured / limit:.2f}"


def format_packed_updates_table(rows, peaks=None) -> str:
    sizes = "x".join(map(str, rows[0]["hidden"])) if rows else "?"
    batch = rows[0]["batch_size"] if rows else "?"
    lines = [
        f"Packed SAC (muscoord/packed_sac.py), learner-updates/s: obs 11, action 8, {sizes} ReLU, batch {batch}, "
        "K learners stacked, every update samples each member's batch from its own replay; a pack's K learners "
        "counted together (K x the pack's updates/s); limit: the matmul peak per core (its best per-thread rate) x torch threads / GFLOP per update; "
        "vs SB3: median over rounds of the ratio within a round",
        "",
        "| torch threads | contender | learner-updates/s, all K learners together | limit at the matmul peak "
        "| measured / limit | vs SB3 | vs SB3, rounds' range |",
        "|---:|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        name = "SB3 SAC.train" if r["contender"] == "sb3" else f"packed {r['contender']}"
        vs = f"{r['vs_sb3']:.2f}x" if r["vs_sb3"] is not None else "-"
        span = f"{r['vs_sb3_low']:.2f}–{r['vs_sb3_high']:.2f}" if r["vs_sb3"] is not None else "-"
        limit = _limit_cells(r["per_learner"], updates_limit(r, peaks), ",.0f")
        lines.append(f"| {r['threads']} | {name} | {r['per_learner']:,.1f} | {limit} | {vs} | {span} |")
    if not any(r["contender"] == "sb3" for r in rows):
        lines += ["", f"SB3 skipped: stable-baselines3 is not installed; {SB3_INSTALL}"]
    return "\n".join(lines)


def format_packed_loop_table(rows, peaks=None) -> str:
    lines = [
        f"Packed training loop (muscoord.learners.packed: build_pack, step, learn), monoped MC {TRAIN_FREQ} Hz "
        "nominal, one env of num_envs = K, frames_per_batch=1: counted per step act + env step + store + one update "
        "of every member; not counted: metrics rows, evaluations, checkpoints (best round); core-ms = wall ms x cores "
        "used; limit: the update's GFLOP at the matmul peak per core, in core-ms, + the env step's core-ms as measured",
        "",
        "| K | precision | torch threads | cores used | wall ms per learner-frame | of it, env step "
        "| core-ms per learner-frame | its limit | measured / limit |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        limit = _limit_cells(r["core_ms"], frame_limit(r, peaks), ".2f")
        lines.append(f"| {r['K']} | {r['precision']} | {r['threads']} | {r['cores']} | "
                     f"{r['wall_ms']:.2f} | {r['env_ms']:.2f} | {r['core_ms']:.2f} | {limit} |")
    return "\n".join(lines)


def _bf16_skipped(cpu, peaks=None) -> str | None:
    """Why the bf16 goal does not apply on this CPU, or None where its bf16 is native: the flags
    say so (avx512_bf16, amx_bf16), or the measured bf16 matmul peak is at least FAST_BF16 x
    fp32's (the rule of algo.precision=auto, muscoord.hardware.bf16_fast)."""
    speedup = _bf16_speedup(peaks)
    if cpu.get("native_bf16") or (speedup is not None and speedup >= FAST_BF16):
        return None
    measured = f", its bf16 matmul measured at {speedup:.2f}x fp32's" if speedup is not None else ""
    if cpu.get("native_bf16") is None:
        return (f"bf16 goal skipped on {cpu['model']}: this CPU's flags cannot be read, so native bf16 is not "
                f"known{measured}")
    return (f"bf16 goal skipped on {cpu['model']}: no native bf16 on this CPU (neither "
            f"{' nor '.join(machine.NATIVE_BF16_FLAGS)}: its bf16 matmuls are emulated{measured})")


def _bf16_speedup(peaks) -> float | None:
    """The 1-thread bf16 matmul peak over fp32's, None where either was not measured."""
    rates = [(peaks or {}).get(p, {}).get(1) for p in ("bf16", "fp32")]
    return rates[0] / rates[1] if all(rates) else None


def _frame_goal(rows, precision: str, peaks, cpu) -> str | None:
    """The goal line of `precision`: the best thread count's core-ms per learner-frame of a pack
    of GOAL_K against its limit, the ratio, met or missed; None without its rows."""
    goal = FRAME_GOALS[precision]
    rows = [r for r in rows if r["K"] == GOAL_K and r["precision"] == precision]
    if not rows:
        return None
    what = (f"goal: packed {GOAL_K} learners {precision} on {cpu['model']}: core-ms per learner-frame at {TRAIN_FREQ} Hz "
            f"<= {goal:g}x its limit")
    limits = [(r, frame_limit(r, peaks)) for r in rows]
    limits = [(r, limit) for r, limit in limits if limit is not None]
    if not limits:
        return f"{what}: skipped, no matmul peak measured (missed)"
    best, limit = min(limits, key=lambda rl: rl[0]["core_ms"] / rl[1])
    ratio = best["core_ms"] / limit
    verdict = "met" if ratio <= goal else "missed"
    return (f"{what} ({_threads(best['threads'])}, {best['cores']} core{'s' if best['cores'] != 1 else ''}): "
            f"{best['core_ms']:.2f} vs {limit:.2f}, {ratio:.2f}x ({verdict})")


def format_train_goals(result, steal: float | None = None, load: float | None = None, cores: int | None = None) -> str:
    """The goal lines of `bench train`, one per precision, each naming the CPU: a pack of
    GOAL_K learners' core-ms per learner-frame against its limit (FRAME_GOALS), at its best
    thread count, with the measured ratio and "(met)" or "(missed)". The bf16 goal only where
    the CPU's bf16 is native (result["cpu"], else `machine.cpu_info()`; or its measured peak),
    else a line saying why it is skipped. The SB3 ratio is no goal: it stays in the packed
    learner's table. With `steal` above BUSY_STEAL, or the 1-minute load average `load` above
    `cores`, a line that the machine was busy."""
    cpu = result.get("cpu") or machine.cpu_info()
    peaks = result.get("peaks")
    lines = []
    for precision in PACKED_PRECISIONS:
        skipped = _bf16_skipped(cpu, peaks) if precision == "bf16" else None
        if skipped:
            lines.append(skipped)
            continue
        line = _frame_goal(result.get("packed_loop", []), precision, peaks, cpu)
        if line:
            lines.append(line)
    if steal is not None and steal > BUSY_STEAL:
        lines.append(f"the host was busy ({steal:.1%} CPU steal): every figure reads slow, the ratios less so")
    if load is not None and cores and load > cores:
        lines.append(f"other processes shared the CPUs (load average {load:.1f} on {cores} cores, which steal does "
                     "not see): every figure reads slow and the 2-thread rows far slower (OpenMP's threads wait)")
    return "\n".join(lines)
