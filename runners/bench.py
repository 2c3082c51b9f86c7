"""Benchmarks: `python -m runners.bench env | step | train`.

env: simulated substeps per second of a bare C loop of mj_step against our env,
     1 and 8 envs, at 3 and 20 Hz (muscoord.bench.env.env_benchmark).
step: where one control step of the env goes: substeps, the env's bookkeeping, the
     controller and observation transforms (muscoord.bench.env.step_breakdown).
train: first the CPU (its bf16 flags) and the measured matmul peaks (muscoord.bench.machine);
     then SAC gradient updates per second of the TorchRL SACLoss reference learner against
     stable-baselines3's SAC.train (optional: pip install -e ".[bench]"); the packed learner
     (K seeds in one process, fp32 and bf16): learner-updates/s, all K learners together,
     against SB3 and against the matmul peak's limit; and the training loop itself
     (muscoord.learners.packed: build_pack, step, learn) at 5 Hz, its core-ms per
     learner-frame against its limit (muscoord.bench.learners.train_benchmark); ending with
     the goal lines, each naming the CPU, its measured ratio and (met) or (missed): five
     packed learners at <= 1.3x their limit in fp32, and <= 1.5x in bf16 where bf16 is native
     (muscoord.bench.tables; the ratio to SB3 is a reading in the table, not a goal).
profile: where the packed update (K=5) and the packed step go, torch.profiler categories and
     timers (muscoord.bench.profile), fp32 (and bf16 where the CPU has it, or with --bf16).
"""

from __future__ import annotations

import argparse
import os
import platform

from muscoord.bench.env import (
    cpu_ticks,
    env_benchmark,
    format_env_goals,
    format_env_table,
    format_step_table,
    steal_share,
    step_breakdown,
)
from muscoord.bench.learners import train_benchmark
from muscoord.bench.machine import cpu_info, format_cpu_line, format_peaks, matmul_peaks
from muscoord.bench.profile import format_profile, profile_step, profile_update
from muscoord.bench.tables import format_train_goals, format_train_table
from muscoord.config import ConfigError
from muscoord.hardware import FAST_BF16

# An env round is a 20 s episode of each contender, in turns (a few seconds): the ratios
# are medians over this many rounds.
ENV_REPEATS = 11
TRAIN_REPEATS = 3
PEAK_SECONDS = 1.0  # of each matmul peak (precision x threads), in rounds


def _bf16_cells(cpu: dict, peaks: dict) -> bool:
    """Whether the bf16 cells are timed: not where the flags say the CPU emulates bf16, unless
    its measured bf16 peak is at least FAST_BF16 x fp32's all the same (auto's rule)."""
    bf16, fp32 = peaks.get("bf16", {}).get(1), peaks.get("fp32", {}).get(1)
    return cpu["native_bf16"] is not False or bool(bf16 and fp32 and bf16 >= FAST_BF16 * fp32)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m runners.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=["env", "step", "train", "profile"], help="which benchmark to run")
    parser.add_argument("--freq", type=int, default=3, help="step: the control frequency, Hz (default 3)")
    parser.add_argument("--num-envs", type=int, default=1, help="step: envs in the batch (default 1)")
    parser.add_argument("--threads", type=int, default=1, help="profile: torch threads (default 1)")
    parser.add_argument("--bf16", action="store_true",
                        help="train, profile: time the bf16 cells on a CPU without native bf16 too (there its matmuls are "
                             "emulated, ~10x slower than fp32, and the bench takes 2-3x as long)")
    parser.add_argument("--repeats", type=int, default=None,
                        help=f"rounds of interleaved runs (default: env {ENV_REPEATS}, train {TRAIN_REPEATS}); "
                             "env: medians over rounds, step and train: the best round")
    args = parser.parse_args(argv)
    if args.repeats is not None and args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    if args.what != "step":  # env, train and profile measure their own fixed rows
        given = [f for f, v, d in (("--freq", args.freq, 3), ("--num-envs", args.num_envs, 1)) if v != d]
        if given:
            parser.error(f"{' and '.join(given)} {'apply' if len(given) > 1 else 'applies'} to `bench step` only; "
                         f"`bench {args.what}` measures fixed rows")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"python {platform.python_version()}")
    ticks = cpu_ticks()
    try:
        if args.what == "env":
            rows = env_benchmark(repeats=args.repeats or ENV_REPEATS)
            print(format_env_table(rows))
        elif args.what == "step":
            parts = step_breakdown(freq=args.freq, repeats=args.repeats or ENV_REPEATS, num_envs=args.num_envs)
            print(format_step_table(parts, freq=args.freq, num_envs=args.num_envs))
        elif args.what == "train":
            cpu = cpu_info()
            print(format_cpu_line(cpu))
            peaks = matmul_peaks(seconds=PEAK_SECONDS)
            print(format_peaks(peaks) + "\n", flush=True)
            precisions = ("fp32", "bf16") if _bf16_cells(cpu, peaks) or args.bf16 else ("fp32",)
            if precisions == ("fp32",):
                print("bf16 cells skipped: no native bf16 on this CPU (its bf16 matmuls are emulated: "
                      f"{peaks['bf16'][1]:.1f} against fp32's {peaks['fp32'][1]:.1f} GFLOP/s above); --bf16 times them\n")
            result = {**train_benchmark(repeats=args.repeats or TRAIN_REPEATS, precisions=precisions),
                      "cpu": cpu, "peaks": peaks}
            print(format_train_table(result))
        elif args.what == "profile":
            cpu = cpu_info()
            peaks = matmul_peaks(seconds=PEAK_SECONDS, threads=tuple(sorted({1, args.threads})))
            precisions = ("fp32", "bf16") if _bf16_cells(cpu, peaks) or args.bf16 else ("fp32",)
            step = profile_step(K=5, threads=args.threads)
            for precision in precisions:
                update = profile_update(K=5, precision=precision, threads=args.threads, peaks=peaks)
                print(format_profile(update, step, format_cpu_line(cpu) + "\n" + format_peaks(peaks)) + "\n")
    except ConfigError as err:  # a bad --freq or --num-envs: say so, no trace
        parser.error(str(err))
    steal = steal_share(ticks, cpu_ticks())
    if steal is not None:
        print(f"\nCPU steal during the run: {steal:.1%} of all CPU time (the VM's host running others)")
    if args.what == "env":
        print(format_env_goals(rows, steal))
    elif args.what == "train":
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
        print(format_train_goals(result, steal, load=load, cores=os.cpu_count()))


if __name__ == "__main__":
    main()
