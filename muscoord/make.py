"""Build the composed env: base body env → controller → observation condition.

`build_env(cfg)` takes a config with the groups `task`, `controller`, `obs` and the
value `freq` (what Hydra composes for `python -m runners.train`); `make_env(...)`
loads those same group files by name and calls it.
"""

from __future__ import annotations

import re

import numpy as np
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import Compose, TransformedEnv

from muscoord.config import ConfigError, check_choice, check_condition, check_control_hz, group_options, load_group
from muscoord.controllers import make_controller
from muscoord.env import LeggedEnv
from muscoord.observations import make_condition

TERRAINS = ("uneven", "flat")


class ComposedEnv(TransformedEnv):
    """The `TransformedEnv` of a `LeggedEnv`, with a direct `step` for the common call.

    `EnvBase.step` and `TransformedEnv._step` spend about as long per control step as
    the env's own bookkeeping (shape asserts, partial-step and preset handling, and
    completing missing done keys twice), which at 20 Hz is a third of the physics.
    `LeggedEnv` always emits `done`, `terminated`, `truncated` and `reward` with their
    spec shapes, so for an input without `_step` (partial steps) or `next` (presets),
    and without type checks, the step is: inverse transforms (on a shallow copy of the
    input's top level, where `Transform.inv` clones nested entries too), base step, transforms.
    Anything else goes through TorchRL's own `step`. A test holds both to the same
    outputs.
    """

    def step(self, tensordict: TensorDictBase) -> TensorDictBase:
        base, keys = self.base_env, tensordict.keys()
        if (
            "_step" in keys
            or "next" in keys
            or self._run_type_checks  # the attribute behind run_type_checks, read directly
            or tensordict.batch_size != base.batch_size
        ):
            return super().step(tensordict)
        # Compose._inv_call and Compose._step, with one iteration of the chain (indexing
        # an nn.ModuleList costs microseconds), on a copy of the input's top level (as
        # Transform.inv's shallow clone, which clones nested entries too: the inverse
        # transforms only set top-level keys)
        transforms = list(self.transform.transforms)
        data_in = TensorDict._new_unsafe(dict(tensordict.items()), batch_size=base.batch_size, device=tensordict.device)
        for t in reversed(transforms):
            data_in = t._inv_call(data_in)
        next_data = base._step(data_in)
        for t in transforms:
            next_data = t._step(data_in, next_data)
        tensordict.set("next", next_data)
        return tensordict


def build_env(
    cfg: DictConfig,
    *,
    num_envs: int = 1,
    seed: int | list[int] = 0,
    terrain: str | None = None,
    record_substeps: bool = False,
    device: str = "cpu",
    num_threads: int | None = None,
) -> ComposedEnv:
    """The env of `cfg` (with cfg.task, cfg.controller, cfg.obs, cfg.freq).

    seed: an int, or one int per env (see `LeggedEnv`).
    num_threads: mujoco.batch's threads for the substeps (default: min(num_envs, CPUs)).
    terrain: "uneven" | "flat", or None for the task config's `terrain.flat`.
    Keys of the returned env: `observation`, `action` (normalized, [num_envs, d_a]),
    `("next", "reward")`, `done`, `terminated`, `truncated`,
    `("next", "reward_terms", NAME)`, and with record_substeps `("next", "substeps", K)`.
    """
    task = cfg.task
    if terrain is None:  # the task config decides
        terrain = "flat" if task.terrain.flat else "uneven"
    check_choice("terrain", terrain, TERRAINS)
    obs_name = check_condition(task, cfg.obs.name)
    allowed = list(task.observation_conditions)
    check_control_hz(cfg.freq, int(task.sim_hz))
    base = LeggedEnv(
        task,
        control_hz=cfg.freq,
        num_envs=num_envs,
        seed=seed,
        flat=terrain == "flat",
        record_substeps=record_substeps,
        device=device,
        num_threads=num_threads,
    )
    controller = make_controller(
        cfg.controller,
        theta_eq_range=base.theta_eq_range,
        n_biarticular=base.n_pairs - base.n_joints,
        muscles=task.muscles,
    )
    condition = make_condition(obs_name, n_joints=base.n_joints, allowed=allowed)
    return ComposedEnv(base, Compose(controller, *condition))


def _controller_cfg(controller) -> DictConfig:
    if isinstance(controller, (dict, DictConfig)):
        return OmegaConf.create(controller)
    name = str(controller)
    match = re.fullmatch(r"fi(\d+(?:\.\d+)?)", name)
    if match and name not in group_options("controller"):
        return OmegaConf.create({"name": "fi", "stiffness": float(match.group(1))})
    return load_group("controller", name)


def env_config(task="monoped", controller="mc", obs="nominal", freq=5) -> DictConfig:
    """The config `make_env` builds from: the named group files, as Hydra composes them."""
    if isinstance(freq, bool) or not isinstance(freq, (int, float, np.integer)):
        raise ConfigError(f"freq must be a number of Hz, got {freq!r}")
    return OmegaConf.create(
        {
            "task": load_group("task", task),
            "controller": _controller_cfg(controller),
            "obs": load_group("obs", obs),
            "freq": freq,
        }
    )


def make_env(
    task: str = "monoped",
    controller: str = "mc",
    obs: str = "nominal",
    freq: int = 5,
    *,
    num_envs: int = 1,
    seed: int | list[int] = 0,
    terrain: str = "uneven",
    record_substeps: bool = False,
    device: str = "cpu",
) -> TransformedEnv:
    """The composed TorchRL env of one experiment cell.

    task: monoped | biped; controller: mc | mo | fi200 | fi300 | fi600 | fi900 | fi<K>;
    obs: nominal | delayed | partial | delayed_partial | substituted (biped: nominal,
    substituted); freq: control frequency in Hz, a divisor of 600.
    """
    cfg = env_config(task, controller, obs, freq)
    return build_env(
        cfg,
        num_envs=num_envs,
        seed=seed,
        terrain=terrain,
        record_substeps=record_substeps,
        device=device,
    )
