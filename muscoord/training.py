"""One run: its checks, its folder, its end (SPEC §7-8). The loop itself is muscoord.pack's.

    run_training(cfg, run_dir)

- `run_training` validates the config, then hands an algo=sac run to `pack.run_pack` as a
  pack of one (the one training loop, read top to bottom in `pack._loop`: one gradient
  step right after each env step) and an algo=sb3_sac run to `sb3_learner.run_sb3`.
- `validate`, `_finished_run` (the read-only look at a folder: refuse another config, skip
  a complete run) and `RESUMABLE_KEYS` decide whether a folder may be trained in.
- `finish_run` is how every run ends: the final evaluation on fresh terrain, episodes.csv,
  results.json.
- `load_policy` reads a run folder's policy back (runners.evaluate, runners.analyze).
"""

from __future__ import annotations

import json
import logging
import os
import random
import shutil
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import InterpolationResolutionError
from tensordict import TensorDictBase
from torchrl.envs import Transform

from muscoord.agent import make_sac
from muscoord.checkpoint import CheckpointError, load_checkpoint, write_atomic, write_error
from muscoord.config import ConfigError, check_choice, load_group
from muscoord.evaluation import EPISODES_FILE, evaluate, scalars, write_episodes
from muscoord.loggers import check_logger
from muscoord.make import build_env
from muscoord.provenance import provenance
from muscoord.runlock import LOCK, RunLock, not_writable
from muscoord.stopping import RunStopped, StopSignals

log = logging.getLogger("muscoord.training")

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.csv"
RESULTS = "results.json"
CONFIG = "config.yaml"
# Seconds between progress-bar redraws: on a terminal, and into a log file (a Slurm job's
# output, a pipe), where each redraw is kept, so a 45-minute run writes ~45 of them.
PROGRESS_SECONDS_TTY, PROGRESS_SECONDS_LOG = 1.0, 60.0

# Keys a run may change on resume: they do not change what is learnt.
RESUMABLE_KEYS = ("resume", "progress", "device", "logger", "eval.final_episodes", "eval.final_stochastic", "hydra",
                  # how the update is computed, not what: same maths up to rounding
                  "algo.fast_loss", "algo.fused_adam", "algo.num_threads", "algo.compile",
                  "algo.compile_mode", "algo.cudagraphs",
                  # package versions and git revision of the code (muscoord.provenance): recorded, not compared
                  "provenance",
                  # how often metrics.csv gets a row, and the pack a run trained in: not what it learns
                  "metrics_interval", "seeds")
# algo keys of muscoord.agent (TorchRL's SACLoss, the bench's learner) that a training run refuses when set.
AGENT_ONLY_KEYS = {"fast_loss": False, "compile": False, "compile_mode": None, "cudagraphs": False, "fused_adam": True}
# Keys an old (TorchRL Collector loop) checkpoint held; load_policy reads its "sac" and "frames".
RESUME_KEYS = ("frames", "wall_time_s", "sac", "rng", "train_episodes")

REPLAY_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


class EpisodeTermSums(Transform):
    """Running episode sums of every reward term: `episode_terms/NAME` [*B, 1].

    The companion of TorchRL's RewardSum (which only sums reward-spec entries; the terms
    are observations of the base env). Zero at reset.
    """

    def __init__(self, terms):
        self.terms = list(terms)
        super().__init__(in_keys=[("reward_terms", t) for t in self.terms],
                         out_keys=[("episode_terms", t) for t in self.terms])

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            previous = tensordict.get(out_key, None)
            value = next_tensordict.get(in_key)
            next_tensordict.set(out_key, value if previous is None else previous + value)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            tensordict_reset.set(out_key, torch.zeros_like(tensordict_reset.get(in_key)))
        return tensordict_reset

    def transform_observation_spec(self, observation_spec):
        observation_spec["episode_terms"] = observation_spec["reward_terms"].clone()
        return observation_spec


class TrainingError(RuntimeError):
    """The run stopped; the message says why and which checkpoint was kept."""


def resolve_device(name: str) -> torch.device:
    """'auto' picks cuda when present, else cpu."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise ConfigError(f"unknown device {name!r}; allowed: auto, cpu, cuda, cuda:<index>") from None
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"device {name!r}: muscoord runs on cpu or cuda; use device=auto, cpu or cuda")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {name!r} asked for but no CUDA device is present; use device=cpu or auto")
    return device


def validate(cfg: DictConfig) -> None:
    """Clear errors for values that would otherwise fail deep inside the run."""
    try:  # a resolver's ConfigError (algo.gamma's discount, e.g. algo.c_nu=30 at 20 Hz) surfaces here
        OmegaConf.to_container(cfg, resolve=True)
    except InterpolationResolutionError as err:
        cause = err.__cause__
        raise ConfigError(str(cause) if isinstance(cause, ConfigError) else str(err).splitlines()[0]) from None
    def positive_int(name, value):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ConfigError(f"{name} must be a positive integer, got {value!r}")

    seed = cfg.seed
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**31:
        raise ConfigError(f"seed must be a whole number from 0 to 2**31 - 1, got {seed!r} "
                          f"({type(seed).__name__}); e.g. seed=3")
    positive_int("total_frames", cfg.total_frames)
    positive_int("eval.interval", cfg.eval.interval)
    positive_int("eval.episodes", cfg.eval.episodes)
    positive_int("eval.final_episodes", cfg.eval.final_episodes)
    positive_int("checkpoint.interval", cfg.checkpoint.interval)
    positive_int("frames_per_batch", cfg.frames_per_batch)
    positive_int("num_envs", cfg.num_envs)
    positive_int("algo.batch_size", cfg.algo.batch_size)
    if cfg.total_frames <= cfg.algo.warmup_frames:
        raise ConfigError(
            f"total_frames={cfg.total_frames} is not above the random warm-up "
            f"algo.warmup_frames={cfg.algo.warmup_frames}: nothing would be learnt"
        )
    check_choice("resume", cfg.resume, ("auto", "never"))
    check_choice("algo.precision", str(cfg.algo.get("precision", "fp32")), ("fp32", "bf16"))
    for key, default in AGENT_ONLY_KEYS.items():  # options of muscoord.agent's TorchRL SACLoss: no run trains with it
        if cfg.algo.get(key, default) != default:
            raise ConfigError(f"algo.{key}={cfg.algo.get(key)}: runs train with the packed learner "
                              f"(muscoord/packed_sac.py), which has no {key}; it configures muscoord.agent for "
                              f"`python -m runners.bench train` only. Drop algo.{key}")
    resolve_device(str(cfg.device))  # an unknown device, or cuda without one, before any folder
    check_logger(cfg)


def identity(cfg: DictConfig) -> dict:
    """What identifies a run in tables: task, controller, obs, freq, seed, budget."""
    return {
        "task": str(cfg.task.name),
        "density": float(cfg.task.density),
        "mass_scale": float(cfg.task.mass_scale),
        "controller": str(cfg.controller.tag),
        "obs": str(cfg.obs.name),
        "freq": int(cfg.freq),
        "seed": int(cfg.seed),
        "total_frames": int(cfg.total_frames),
    }


def _comparable(cfg: DictConfig) -> dict:
    data = OmegaConf.to_container(cfg, resolve=True)
    for key in RESUMABLE_KEYS:
        parts = key.split(".")
        node = data
        for part in parts[:-1]:
            node = node.get(part, {})
        node.pop(parts[-1], None)
    return data


def _differences(a, b, prefix="") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            out += _differences(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [] if a == b else [f"{prefix[:-1]}: {a!r} -> {b!r}"]


def _absent_keys(defaults: dict, saved: dict, prefix: str = "") -> list[str]:
    """Dotted keys of `defaults` (nested dicts) that `saved` lacks."""
    out = []
    for key, value in defaults.items():
        if key not in saved:
            out.append(f"{prefix}{key}")
        elif isinstance(value, dict) and isinstance(saved[key], dict):
            out += _absent_keys(value, saved[key], f"{prefix}{key}.")
    return out


# ---------------------------------------------------------------------------- files
def write_json_atomic(data: dict, path: Path) -> None:
    """JSON via a per-process temp file, fsync, rename; a full disk raises DiskFullError."""
    text = (json.dumps(data, indent=2) + "\n").encode()
    write_atomic(Path(path), lambda f: f.write(text))


def _write_or_stop(write: Callable[[], None], prefix: str = "", path: Path | None = None, *,
                   log_to: logging.Logger | None = None, names: str = "") -> None:
    """Run a file write; a full disk or an unwritable file stops the run with a one-line
    TrainingError (also in train.log) instead of a traceback. `path`: the file a plain
    write (not one of muscoord.checkpoint's) goes to, named in the error of an OSError;
    `log_to`: the logger of the error line (a pack member's); `names`: what the raised
    message starts with (a pack member's "seed <s>: ")."""
    try:
        try:
            write()
        except OSError as err:
            if path is None:
                raise
            raise write_error(path, err) from None
    except CheckpointError as err:
        (log_to or log).error("%s%s", prefix, err)
        raise TrainingError(f"{names}{prefix}{err}") from None


def _rng_state() -> dict:
    """torch (CPU), numpy and python RNG states, and every CUDA device's when CUDA is present."""
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"].cpu())  # a checkpoint loaded with map_location=cuda moved it
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    cuda = state.get("cuda")
    if cuda is not None and torch.cuda.is_available():
        if len(cuda) != torch.cuda.device_count():
            log.warning("the checkpoint holds the RNG states of %d CUDA device(s), this machine has %d: "
                        "restoring the first %d", len(cuda), torch.cuda.device_count(),
                        min(len(cuda), torch.cuda.device_count()))
        for index, device_state in enumerate(cuda[: torch.cuda.device_count()]):
            torch.cuda.set_rng_state(device_state.cpu(), index)


def seed_everything(seed: int, deterministic: bool) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    if deterministic:
        torch.use_deterministic_algorithms(True)


# ---------------------------------------------------------------------------- the run
def metric_columns(term_names) -> list[str]:
    return (
        ["frames", "wall_time_s", "fps", "episodes", "unstable_episodes", "train_return",
         "train_normalized_return"]
        + [f"train_{t}" for t in term_names]
        + ["eval_return", "eval_normalized_return", "eval_return_std", "eval_success_rate",
           "eval_forward_speed"]
        + ["loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"]
    )


def run_training(cfg: DictConfig, run_dir: str | Path, on_accept: Callable[[], None] | None = None) -> dict:
    """Train per cfg in run_dir (created if needed); return the results dict.

    A run of algo=sac is a pack of one (muscoord.pack.run_pack, the one training loop: one
    gradient step right after each env step, SPEC §7); algo=sb3_sac is stable-baselines3's
    loop (muscoord.sb3_learner). Either way, in this order, so that a refused or rejected
    run touches nothing:
    1. validate the config: a bad one raises ConfigError and leaves no folder (an empty
       one made for it, e.g. by Hydra, is removed);
    2. read the folder, writing nothing: a different config is refused (ConfigError), a
       complete run (results.json) is returned as it is, read-only folder or not;
    3. take the folder's lock (muscoord.runlock): FolderInUse names a live holder, an
       unwritable folder is a ConfigError; then train. A ConfigError from here on (e.g. an
       absent CUDA device) removes the folder again if it held nothing before;
    4. `on_accept()` once the run is built and config.yaml written (runners.train writes
       Hydra's .hydra/ copy there);
    5. SIGTERM/SIGINT/SIGUSR2 stop the run at the next step with a checkpoint and raise
       RunStopped (muscoord.stopping); a Python handler that was there before is called then.
    """
    run_dir = Path(run_dir)
    try:
        validate(cfg)
        if cfg.algo.get("name") != "sb3_sac":
            from muscoord.pack import run_pack  # (imports this module)

            return run_pack(cfg, [int(cfg.seed)], [run_dir], on_accept=on_accept)[0]
    except ConfigError:
        _remove_if_empty(run_dir)
        raise
    done = _finished_run(cfg, run_dir)
    if done is not None:
        return done
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except PermissionError as err:
        raise not_writable(run_dir, err) from None
    remove = False
    try:
        with RunLock(run_dir) as lock:
            fresh = {p.name for p in run_dir.iterdir()} <= {LOCK}
            try:
                return _locked_sb3_run(cfg, run_dir, lock, on_accept)
            except ConfigError:
                remove = fresh  # a rejected config leaves no folder behind
                raise
    finally:
        if remove:
            shutil.rmtree(run_dir, ignore_errors=True)


def _locked_sb3_run(cfg: DictConfig, run_dir: Path, lock: RunLock, on_accept) -> dict:
    from muscoord.sb3_learner import run_sb3

    done = _finished_run(cfg, run_dir)  # finished by the lock's last holder meanwhile
    if done is not None:
        return done
    _check_writable(run_dir)
    with ExitStack() as cleanup:
        handler = _attach_file_log(run_dir)
        if handler is not None:
            cleanup.callback(_detach_file_log, handler)
        lock.log_takeover()
        stop = cleanup.enter_context(StopSignals())
        try:
            results = run_sb3(cfg, run_dir, stop, cleanup, on_accept)
            if stop.requested:  # came during the final evaluation, which then finished
                log.info("%s came during the final evaluation: the run finished all the same", stop.name)
            return results
        except RunStopped:
            stop.call_previous()  # e.g. submitit's requeue, now that the checkpoint is written
            raise


def _finished_run(cfg: DictConfig, run_dir: Path) -> dict | None:
    """A read-only look at a folder: refuse one that holds another config (or any run, with
    resume=never); return the results of a complete run; None for a run to start or go on."""
    config_path = run_dir / CONFIG
    if not config_path.exists():
        return None
    if cfg.resume == "never":
        raise ConfigError(f"{run_dir} already holds a run and resume=never; pick another hydra.run.dir")
    try:
        saved = OmegaConf.load(config_path)
    except Exception as err:  # not YAML, or not readable
        raise ConfigError(f"{config_path} cannot be read ({type(err).__name__}: {err}); "
                          f"move the folder aside or pick another hydra.run.dir") from None
    diff = _differences(_comparable(saved), _comparable(cfg))
    learners = [str(c.get("algo", {}).get("name", None) or "sac") for c in (saved, cfg)]
    if diff and learners[0] != learners[1]:
        raise ConfigError(
            f"{run_dir} holds a run with a different config, another learner (algo={learners[0]}; this config "
            f"is algo={learners[1]}); refusing to resume it. Differences (saved -> now): {'; '.join(diff)}. Use another hydra.run.dir.")
    if diff:
        raise ConfigError(
            f"{run_dir} holds a run with a different config; refusing to resume it. "
            f"Differences (saved -> now): {'; '.join(diff)}. Use another hydra.run.dir."
        )
    results_path = run_dir / RESULTS
    if results_path.exists():
        try:
            results = json.loads(results_path.read_text())
        except (OSError, ValueError) as err:
            raise ConfigError(f"{results_path} cannot be read ({err}); remove it to run the final "
                              f"evaluation again from the last checkpoint") from None
        log.info("%s is complete (results.json present): nothing to do", run_dir)
        return results
    return None


def _remove_if_empty(run_dir: Path) -> None:
    try:
        run_dir.rmdir()  # only an empty folder: one that Hydra made for this command
    except OSError:
        pass


def _check_writable(run_dir: Path) -> None:
    """ConfigError naming the folder when files cannot be made in it (read-only, immutable)."""
    probe = run_dir / f".write-probe-{os.getpid()}"
    try:
        probe.touch()
        probe.unlink()
    except OSError as err:
        raise not_writable(run_dir, err) from None


def finish_run(cfg: DictConfig, policy, eval_env, final_seed: int, results: dict, run_dir: Path, *, start: float,
               last_ckpt_frames, logger, frames: int, label: str = "", rng_seed: int | None = None,
               log_to: logging.Logger | None = None) -> dict:
    """The final evaluation (SPEC §8) of `policy` on the run's fresh terrains (`final_seed`),
    deterministic and, with eval.final_stochastic, sampled; then episodes.csv, results.json
    (`results`: the run's identity, completed here), the logger's final scalars, the log line.
    `start`: the run's perf_counter origin; `rng_seed`: the sampled actions draw from torch's
    generator seeded so (a pack member's own seed), not from the process's; `log_to`: the
    logger of the final line (a pack member's). Shared by the
    packed loop (muscoord.pack) and the SB3 loop."""

    def final_evaluation(deterministic: bool) -> dict:
        eval_env.set_seed(final_seed)
        with torch.random.fork_rng(enabled=rng_seed is not None):
            if rng_seed is not None:
                torch.manual_seed(rng_seed)
            return evaluate(policy, eval_env, int(cfg.eval.final_episodes), deterministic=deterministic)

    final = final_evaluation(deterministic=True)
    results = {**results, **scalars(final)}
    noisy = None
    if cfg.eval.final_stochastic:  # the same terrains, sampled actions: robustness to action noise
        noisy = final_evaluation(deterministic=False)
        for key in ("success_rate", "normalized_return_mean", "normalized_return_std", "forward_speed_mean"):
            results[f"stochastic_{key}"] = noisy[key]
    results["wall_time_s"] = round(time.perf_counter() - start, 2)
    results["provenance"] = provenance()  # package versions, git revision (of the code that finished the run)
    _write_or_stop(lambda: write_episodes(final, run_dir / EPISODES_FILE, noisy),
                   f"{EPISODES_FILE} not written (checkpoint.pt holds frame {last_ckpt_frames}): ", log_to=log_to)  # before results.json
    _write_or_stop(lambda: write_json_atomic(results, run_dir / RESULTS),
                   f"results.json not written (checkpoint.pt holds frame {last_ckpt_frames}): ", log_to=log_to)
    if logger is not None:
        for key in ("success_rate", "normalized_return_mean", "normalized_return_std"):
            logger.log_scalar(f"final/{key}", results[key], step=frames)
    (log_to or log).info("final%s: success %.0f%%, normalized return %.3f ± %.3f over %d episodes", label,
             100 * results["success_rate"], results["normalized_return_mean"],
             results["normalized_return_std"], results["episodes"])
    return results


def _attach_file_log(run_dir: Path) -> logging.Handler | None:
    """Also write muscoord's log lines to <run_dir>/train.log, unless a handler already does.

    Returns the handler to detach when the run ends (launchers reuse processes); None, with
    a warning, when train.log cannot be opened (a read-only folder).
    """
    path = os.path.abspath(run_dir / "train.log")
    loggers = [logging.getLogger(), logging.getLogger("muscoord")]
    logging.getLogger("muscoord").setLevel(logging.INFO)
    if any(getattr(h, "baseFilename", None) == path for lg in loggers for h in lg.handlers):
        return None
    try:
        handler = logging.FileHandler(path)
    except OSError as err:
        log.warning("cannot write %s (%s): log lines go to the console only", path, err.strerror)
        return None
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    logging.getLogger("muscoord").addHandler(handler)
    return handler


def _detach_file_log(handler: logging.Handler) -> None:
    logging.getLogger("muscoord").removeHandler(handler)
    handler.close()


def load_policy(run_dir: str | Path, device="cpu"):
    """(config, policy, frames) of a run folder's last readable checkpoint.

    checkpoint.pt, else checkpoint.prev.pt when the latest is unreadable (said in the log);
    ConfigError when the folder holds no config.yaml or no readable checkpoint.
    """
    run_dir = Path(run_dir)
    loaded = None
    if (run_dir / CONFIG).exists():
        try:
            loaded = load_checkpoint(run_dir / CHECKPOINT, (("sac", "packed_sac"), "frames"), map_location=device)
        except CheckpointError as err:
            raise ConfigError(str(err)) from None
    if loaded is None:
        raise ConfigError(f"{run_dir} is not a run folder with {CONFIG} and {CHECKPOINT}")
    state = loaded[0]
    cfg = OmegaConf.load(run_dir / CONFIG)
    # a run saved before a task key existed: that key takes today's default, said aloud
    defaults = load_group("task", cfg.task.name)
    filled = _absent_keys(OmegaConf.to_container(defaults), OmegaConf.to_container(cfg.task))
    if filled:
        log.warning(
            "%s was saved before these task keys existed; they take today's defaults: %s",
            run_dir, ", ".join(f"task.{key}={OmegaConf.select(defaults, key)!r}" for key in filled),
        )
    cfg.task = OmegaConf.merge(defaults, cfg.task)
    if "packed_sac" in state:  # a member of a pack (muscoord.pack): the same actor, from its stacked slice
        from muscoord.pack import member_policy

        return cfg, member_policy(cfg.algo, state, device=device), int(state["frames"])
    probe = build_env(cfg, num_envs=1, seed=0, device=device)
    sac = make_sac(cfg.algo, obs_dim=probe.observation_spec["observation"].shape[-1],
                   action_dim=probe.action_spec.shape[-1], gamma=float(cfg.algo.gamma), device=device)
    sac.load_state_dict(state["sac"])
    return cfg, sac.policy, int(state["frames"])


def random_policy(env):
    """Uniform random actions in [-1, 1]^d_a: the baseline of a policy that learnt nothing."""
    def act(td: TensorDictBase) -> TensorDictBase:
        return env.rand_action(td)
    return act
