"""A run folder's policy read back, whichever learner trained it (runners.evaluate, analyze).

    cfg, policy, frames = load_policy(".../seed0")

`policy` reads "observation" and writes "action" (deterministic under
ExplorationType.DETERMINISTIC), as `muscoord.evaluation.evaluate` wants: a pack member's
actor from its stacked slice (algo=sac), SB3's actor (algo=sb3_sac), or the actor of a
checkpoint of the old TorchRL Collector loop ("sac": SACLoss's state dict).
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase

from muscoord.checkpoint import CheckpointError, load_checkpoint
from muscoord.config import ConfigError, load_group
from muscoord.learners import packed, sb3
from muscoord.packed_sac import make_policy
from muscoord.rundir import CHECKPOINT, CONFIG, RUN_LOG

log = logging.getLogger(RUN_LOG)
OLD_ACTOR = "actor_network_params.module.0.module.0."  # SACLoss's keys of the old loop's actor MLP


def load_policy(run_dir: str | Path, device="cpu"):
    """(config, policy, frames) of a run folder's last readable checkpoint.

    checkpoint.pt, else checkpoint.prev.pt when the latest is unreadable (said in the log);
    ConfigError (one line) when the folder holds no config.yaml or no readable checkpoint.
    """
    run_dir = Path(run_dir)
    config_path = run_dir / CONFIG
    if not config_path.exists():
        raise ConfigError(f"{run_dir} is not a run folder with {CONFIG} and {CHECKPOINT}")
    cfg = OmegaConf.load(config_path)
    learner_keys = ("sb3_model",) if sb3.is_sb3(cfg) else (("sac", "packed_sac"),)
    try:
        loaded = load_checkpoint(run_dir / CHECKPOINT, learner_keys + ("frames",),
                                 map_location="cpu" if sb3.is_sb3(cfg) else device)
    except CheckpointError as err:
        raise ConfigError(str(err)) from None
    if loaded is None:
        raise ConfigError(f"{run_dir} is not a run folder with {CONFIG} and {CHECKPOINT}")
    state = loaded[0]
    if sb3.is_sb3(cfg):
        return cfg, sb3.sb3_policy(sb3.load_model(state, device)), int(state["frames"])
    cfg.task = _task_with_defaults(cfg, run_dir)
    if "packed_sac" in state:  # a member of a pack (a solo run is a pack of one)
        return cfg, packed.member_policy(cfg.algo, state, device=device), int(state["frames"])
    return cfg, _old_loop_policy(cfg.algo, state["sac"], device), int(state["frames"])


def _task_with_defaults(cfg, run_dir: Path):
    """cfg.task with today's default for every task key a run saved before it existed, said aloud."""
    defaults = load_group("task", cfg.task.name)
    filled = _absent_keys(OmegaConf.to_container(defaults), OmegaConf.to_container(cfg.task))
    if filled:
        log.warning(
            "%s was saved before these task keys existed; they take today's defaults: %s",
            run_dir, ", ".join(f"task.{key}={OmegaConf.select(defaults, key)!r}" for key in filled),
        )
    return OmegaConf.merge(defaults, cfg.task)


def _absent_keys(defaults: dict, saved: dict, prefix: str = "") -> list[str]:
    """Dotted keys of `defaults` (nested dicts) that `saved` lacks."""
    out = []
    for key, value in defaults.items():
        if key not in saved:
            out.append(f"{prefix}{key}")
        elif isinstance(value, dict) and isinstance(saved[key], dict):
            out += _absent_keys(value, saved[key], f"{prefix}{key}.")
    return out


def _old_loop_policy(algo, sac_state: dict, device):
    """The actor of an old-loop checkpoint (TorchRL SACLoss's state dict under "loss"):
    the same MLP -> NormalParamExtractor -> TanhNormal, its Linear layers loaded in order."""
    weights = {k[len(OLD_ACTOR):]: v for k, v in sac_state["loss"].items() if k.startswith(OLD_ACTOR)}
    first, last = weights["0.weight"], weights[f"{2 * (len(algo.hidden))}.weight"]
    policy, mlp = make_policy(first.shape[1], last.shape[0] // 2, algo.hidden, device)
    with torch.no_grad():
        mlp.load_state_dict({k: v.to(device) for k, v in weights.items()})
    return policy


def random_policy(env):
    """Uniform random actions in [-1, 1]^d_a: the baseline of a policy that learnt nothing."""
    def act(td: TensorDictBase) -> TensorDictBase:
        return env.rand_action(td)
    return act
