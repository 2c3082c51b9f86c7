"""Re-evaluate a saved policy: `python -m runners.evaluate run=<run dir> [episodes=100]
[terrain=uneven|flat] [seed=S] [stochastic=false] [policy=trained|random|stand] [out=<file>]`.

Loads <run dir>/config.yaml and checkpoint.pt (or, in a folder of an exported policy,
`runners.fidelity publish`, config.yaml and policy.pt), runs the deterministic policy (or the
stochastic one with stochastic=true) for `episodes` episodes on fresh terrain drawn
from `seed` (default: the run's own evaluate seed, `muscoord.evaluation.eval_seeds`:
terrain no training or evaluation episode of any run saw), and writes the fields of
results.json to `out` (default <run dir>/evaluation.json). policy=random acts uniformly
at random on the same terrain: the baseline of a policy that learnt nothing (default
out: <run dir>/evaluation_random.json); policy=stand holds the legs straight at the largest
monoarticular stiffness, a constant command (muscoord.policies.stand_still_policy; default out:
<run dir>/evaluation_stand.json); either records trained_frames 0. Beside the table's scores it
gives what the learner maximises, the discounted return from the start state with the run's γ
(`discounted_return_mean`).
It computes as the run's own full evaluations did: torch on the run's evaluation threads
(`eval.num_threads`, else `algo.num_threads`: the actor's matmuls round differently with the thread count) and sampled actions drawn from
torch's generator seeded with the run's seed, so `seed=<the run's final seed>
episodes=<eval.final_episodes>` gives again, on a CPU of the same instruction set, every row
of the run's results_at/<frames>.episodes.csv for a policy saved at <frames>.
Before running it checks that `out` can be written (a read-only run folder: pass out=<writable file>).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import torch

from muscoord.config import ConfigError
from muscoord.evaluation import eval_seeds, evaluate, scalars
from muscoord.make import TERRAINS, build_env
from muscoord.checks import identity
from muscoord.policies import load_policy, random_policy, stand_still_policy  # a run of either learner (algo=sac or sb3_sac)
from muscoord.rundir import write_json_atomic
from muscoord.threads import eval_threads, torch_threads
from runners._args import parse_key_values

USAGE = __doc__


ALLOWED = ("run", "episodes", "terrain", "seed", "stochastic", "out", "device", "policy")


def check_writable(path: Path) -> None:
    """ConfigError unless a file can be created beside `path` (a probe file, removed at once).

    A real write: as root, permission bits and os.access say yes where a read-only mount says no.
    """
    remedy = "pass out=<writable file>"
    if path.is_dir():
        raise ConfigError(f"cannot write {path}: it is a folder; {remedy}")
    probe = path.parent / f".{path.name}.probe-{os.getpid()}"
    try:
        with open(probe, "x"):
            pass
        probe.unlink()
    except OSError as err:
        raise ConfigError(f"cannot write {path} ({err.strerror or err}); {remedy}") from None


def whole_number(key: str, value) -> int:
    """`value` (a command-line string or a config int) as an int, or a ConfigError naming `key`."""
    try:
        return int(value)
    except ValueError:
        raise ConfigError(f"{key} must be a whole number, got {value!r}; e.g. {key}=3") from None


def main(argv=None) -> dict:
    try:
        args = parse_key_values(sys.argv[1:] if argv is None else argv, ALLOWED, USAGE)
        run_dir = Path(args["run"])
        cfg, policy, frames = load_policy(run_dir, device=args.get("device", "cpu"))
        episodes = whole_number("episodes", args.get("episodes", cfg.eval.final_episodes))
        terrain = args.get("terrain", "flat" if cfg.task.terrain.flat else "uneven")
        if terrain not in TERRAINS:
            raise ConfigError(f"unknown terrain {terrain!r}; allowed: {', '.join(TERRAINS)}")
        seed = whole_number("seed", args.get("seed", eval_seeds(int(cfg.seed), int(cfg.eval.seed_offset)).evaluate))
        stochastic = str(args.get("stochastic", "false")).lower() in ("1", "true", "yes")
        if episodes < 1:
            raise ConfigError(f"episodes must be >= 1, got {episodes}")
        which = args.get("policy", "trained")
        if which not in ("trained", "random", "stand"):
            raise ConfigError(f"unknown policy {which!r}; allowed: trained, random, stand")
        default = "evaluation.json" if which == "trained" else f"evaluation_{which}.json"
        path = Path(args.get("out", run_dir / default))
        check_writable(path)
    except (ConfigError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    env = build_env(cfg, num_envs=min(episodes, int(cfg.eval.episodes)), seed=seed, terrain=terrain,
                    device=args.get("device", "cpu"))
    if which != "trained":
        policy = {"random": random_policy, "stand": stand_still_policy}[which](env)
    gamma = float(cfg.algo.gamma)
    with torch_threads(eval_threads(cfg)), torch.random.fork_rng():  # sampled actions as the run's full evaluations draw them
        torch.manual_seed(int(cfg.seed))
        result = evaluate(policy, env, episodes, deterministic=not stochastic, gamma=gamma)
    out = {**identity(cfg), **scalars(result),
           "trained_frames": frames if which == "trained" else 0, "terrain": terrain, "eval_seed": seed,
           "stochastic": stochastic, "policy": which, "gamma": gamma}
    try:
        write_json_atomic(out, path)
    except (OSError, RuntimeError) as err:  # unwritable after all (full disk, ...): keep the result on stdout
        print(json.dumps(out, indent=2))
        print(f"error: {err}; the result above was not saved", file=sys.stderr)
        sys.exit(2)
    print(f"{path}: success {100 * out['success_rate']:.0f}%, normalized return "
          f"{out['normalized_return_mean']:.3f} ± {out['normalized_return_std']:.3f}, discounted return "
          f"(γ={gamma:g}, what the learner maximises) {out['discounted_return_mean']:.2f} over {out['episodes']} episodes")
    return out


if __name__ == "__main__":
    main()
