"""Benchmarks: `python -m runners.bench env`.

env: simulated substeps per second of a bare C loop of mj_step against our env,
     1 and 8 envs, at 3 and 20 Hz (muscoord.benchmarks.env_benchmark).
step: where one control step of the env goes: substeps, the env's bookkeeping, the
     controller and observation transforms (muscoord.benchmarks.step_breakdown).
train: SAC gradient updates per second, ours against stable-baselines3's SAC.train
     (optional: pip install -e ".[bench]"), training frames per second against
     1 / (env + update time), and the packed learner (K seeds in one process, fp32 and
     bf16): learner-updates/s against SB3 and the packed 5 Hz loop's core-ms per
     learner-frame, ending with goal lines (muscoord.benchmarks.train_benchmark).
"""

from __future__ import annotations

import argparse
import os
import platform

from muscoord.benchmarks import (
    cpu_ticks,
    env_benchmark,
    format_env_goals,
    format_env_table,
    format_step_table,
    format_train_goals,
    format_train_table,
    steal_share,
    step_breakdown,
    train_benchmark,
)
from muscoord.config import ConfigError

# An env round is a 20 s episode of each contender, in turns (a few seconds): the ratios
# are medians over this many rounds.
ENV_REPEATS = 11
TRAIN_REPEATS = 3


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m runners.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=["env", "step", "train"], help="which benchmark to run")
    parser.add_argument("--freq", type=int, default=3, help="step: the control frequency, Hz (default 3)")
    parser.add_argument("--num-envs", type=int, default=1, help="step: envs in the batch (default 1)")
    parser.add_argument("--repeats", type=int, default=None,
                        help=f"rounds of interleaved runs (default: env {ENV_REPEATS}, train {TRAIN_REPEATS}); "
                             "env: medians over rounds, step and train: the best round")
    args = parser.parse_args(argv)
    if args.repeats is not None and args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.what != "step":  # env and train measure their own fixed rows
        given = [f for f, v, d in (("--freq", args.freq, 3), ("--num-envs", args.num_envs, 1)) if v != d]
        if given:
            parser.error(f"{' and '.join(given)} apply to `bench step` only; `bench {args.what}` measures fixed rows")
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
            result = train_benchmark(repeats=args.repeats or TRAIN_REPEATS)
            print(format_train_table(result))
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
