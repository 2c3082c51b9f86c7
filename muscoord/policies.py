"""A run folder's policy read back, whichever learner trained it (runners.evaluate, analyze).

    cfg, policy, frames = load_policy(".../seed0")
    export_policy(".../seed0", "published/seed0")   # config.yaml + policy.pt: the actor alone

An exported folder (`export_policy`: the run's config.yaml and policy.pt, the actor's weights
and nothing else, ~0.3 MB for the 256x256 MLP) loads with `load_policy` as a run folder does.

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

from muscoord.checkpoint import CheckpointError, load_checkpoint, write_atomic
from muscoord.config import ConfigError, load_group
from muscoord.controllers import ImpedanceController
from muscoord.learners import packed, sb3
from muscoord.packed_sac import make_policy
from muscoord.rundir import CHECKPOINT, CONFIG, RUN_LOG

POLICY = "policy.pt"                 # an exported policy: the actor's MLP, its sizes and frames
POLICY_FORMAT = "muscoord-policy/1"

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
        raise ConfigError(f"{run_dir} is not a run folder with {CONFIG} and {CHECKPOINT} (or an exported "
                          f"policy's {CONFIG} and {POLICY})")
    cfg = OmegaConf.load(config_path)
    if not (run_dir / CHECKPOINT).exists() and (run_dir / POLICY).exists():
        cfg.task = _task_with_defaults(cfg, run_dir)
        policy, frames = _exported_policy(run_dir / POLICY, device)
        return cfg, policy, frames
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


def export_policy(run_dir: str | Path, dest: str | Path) -> int:
    """Write the policy of `run_dir`'s last readable checkpoint into folder `dest`: the run's
    config.yaml and policy.pt (the actor MLP's state dict, its sizes and the frames it trained),
    no critic, optimiser state or replay buffer. The frames exported. A TorchRL-actor run
    (algo=sac: a pack member, or the old loop) only; SB3's is refused in one line."""
    run_dir, dest = Path(run_dir), Path(dest)
    saved = OmegaConf.load(run_dir / CONFIG) if (run_dir / CONFIG).exists() else None
    if saved is not None and sb3.is_sb3(saved):
        raise ConfigError(f"{run_dir} is a stable-baselines3 run: export_policy writes TorchRL actors only "
                          "(score it in place: runners.evaluate run=...)")
    cfg, policy, frames = load_policy(run_dir)
    mlp = _mlp_of(policy)
    dest.mkdir(parents=True, exist_ok=True)
    state = {"format": POLICY_FORMAT, "frames": frames, "obs_dim": mlp[0].in_features,
             "action_dim": mlp[-1].out_features // 2, "hidden": [int(h) for h in cfg.algo.hidden],
             "mlp": {k: v.detach().cpu().clone() for k, v in mlp.state_dict().items()}}
    write_atomic(dest / POLICY, lambda f: torch.save(state, f))
    config = (run_dir / CONFIG).read_bytes()
    write_atomic(dest / CONFIG, lambda f: f.write(config))
    return frames


def _mlp_of(policy):
    """The MLP inside `make_policy`'s ProbabilisticActor (TensorDictModule -> Sequential(MLP, extractor))."""
    return policy.module[0].module[0]


def _exported_policy(path: Path, device):
    """(policy, frames) of an `export_policy` file."""
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # torn or foreign file: one line
        raise ConfigError(f"{path} is not a readable exported policy ({type(err).__name__}); export it again "
                          "(python -m runners.fidelity publish ...)") from None
    if not isinstance(state, dict) or state.get("format") != POLICY_FORMAT:
        raise ConfigError(f"{path} is not an exported policy of format {POLICY_FORMAT}")
    policy, mlp = make_policy(state["obs_dim"], state["action_dim"], state["hidden"], device)
    with torch.no_grad():
        mlp.load_state_dict({k: v.to(device) for k, v in state["mlp"].items()})
    return policy, int(state["frames"])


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


def stand_still_policy(env):
    """A constant command that holds every joint at θ_eq = 0 (the legs straight, the body's
    initial pose) with the largest monoarticular stiffness (MO, MC; FI keeps its own) and no
    biarticular pair: the baseline of a policy that only stands, which no learning is needed for."""
    controller = next(t for t in env.transform if isinstance(t, ImpedanceController))
    nj, nb = controller.n_joints, controller.n_biarticular
    theta = -1.0 - 2.0 * controller.theta_low / controller.theta_span  # a with θ_eq = low + (a + 1)/2 span = 0
    parts = [theta, torch.ones(nj) if controller.kind != "fi" else torch.ones(0),
             -torch.ones(nb) if controller.kind == "mc" else torch.ones(0)]
    action = torch.cat(parts).to(torch.float32)

    def act(td: TensorDictBase) -> TensorDictBase:
        td["action"] = action.to(td.device).expand(*td.batch_size, -1).clone()
        return td
    return act


def random_policy(env):
    """Uniform random actions in [-1, 1]^d_a: the baseline of a policy that learnt nothing."""
    def act(td: TensorDictBase) -> TensorDictBase:
        return env.rand_action(td)
    return act
