"""The envs as Gymnasium envs: `muscoord/Monoped-v0` and `muscoord/Biped-v0`.

    import gymnasium, muscoord.gym   # or gymnasium.make("muscoord.gym:muscoord/Monoped-v0", ...)
    env = gymnasium.make("muscoord/Monoped-v0", controller="mc", obs="delayed", freq=5,
                         terrain="uneven", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

`MuscoordEnv` is a thin wrapper over `make_env(..., num_envs=1)`: the same physics,
controller and observation transforms, one env of the batch. Observations: float32
[d_o] (the condition's `observation`); actions: float32 in [-1, 1]^d_a (the
controller's normalized action). `terminated`: a fall or an unstable simulation;
`truncated`: the 20 s time limit. `info["reward_terms"][NAME]` holds each reward term
(their sum is the reward), `info["forward_velocity"]` the mean ẋ of the period (m/s),
`info["unstable"]` whether the simulation went unstable. `reset(seed=s)` restarts the
episodes of `make_env(..., seed=s)`: episode e draws from `default_rng([s, 0, e])`.
`render()` with `render_mode="rgb_array"`: uint8 [height, width, 3] of the current pose.

Gymnasium 1.x no longer loads envs from package entry points: import this module (or
name it in the id as above) to register the ids.
"""

from __future__ import annotations

try:
    import gymnasium
except ModuleNotFoundError as err:  # an optional extra
    raise ModuleNotFoundError(
        'muscoord.gym needs gymnasium, which is not installed: pip install "muscoord[gym]"'
    ) from err

import numpy as np
import torch
from gymnasium import spaces

from muscoord.config import ConfigError
from muscoord.make import build_env, make_env
from muscoord.rendering import FrameRenderer

IDS = {"muscoord/Monoped-v0": "monoped", "muscoord/Biped-v0": "biped"}
OPTIONS = ("controller", "obs", "freq", "terrain", "render_mode", "width", "height")
RENDER_MODES = ("rgb_array",)


class MuscoordEnv(gymnasium.Env):
    """One monoped or biped (per `task`) as a Gymnasium env; see the module docstring.

    Args:
        task: monoped | biped (set by the registered id).
        controller, obs, freq, terrain: as `make_env`.
        render_mode: None or "rgb_array".
        width, height: frame size of `render()`, pixels.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 5}

    def __init__(
        self,
        task: str = "monoped",
        controller: str = "mc",
        obs: str = "nominal",
        freq: int = 5,
        terrain: str = "uneven",
        render_mode: str | None = None,
        width: int = 320,
        height: int = 240,
        **unknown,
    ):
        if unknown:
            raise ConfigError(
                f"unknown argument(s) {', '.join(sorted(unknown))} for the muscoord {task} env; "
                f"allowed: {', '.join(OPTIONS)}"
            )
        self._wrap(make_env(task, controller, obs, freq, num_envs=1, seed=0, terrain=terrain), render_mode, width, height)

    @classmethod
    def from_config(cls, cfg, render_mode: str | None = None, width: int = 320, height: int = 240) -> "MuscoordEnv":
        """The env of a composed run config (cfg.task, cfg.controller, cfg.obs, cfg.freq:
        what `runners.train` trains on), through `build_env`, the task's own terrain setting."""
        env = cls.__new__(cls)
        env._wrap(build_env(cfg, num_envs=1, seed=0), render_mode, width, height)
        return env

    def _wrap(self, torchrl_env, render_mode, width, height) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ConfigError(f"render_mode {render_mode!r} is not supported; allowed: None, {', '.join(RENDER_MODES)}")
        self.torchrl_env = torchrl_env
        self.legged = torchrl_env.base_env
        self.render_mode, self.width, self.height = render_mode, width, height
        self.metadata = {**self.metadata, "render_fps": self.legged.control_hz}
        if render_mode is not None:  # fail now, in one line, where no GL backend exists
            FrameRenderer(self.legged.body.model, height, width).close()
        d_obs = self.torchrl_env.observation_spec["observation"].shape[-1]
        d_act = self.torchrl_env.action_spec.shape[-1]
        self.observation_space = spaces.Box(-np.inf, np.inf, (d_obs,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (d_act,), np.float32)
        self._td = None  # the TorchRL env's last output: the input of the next step
        self._seeded = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """(observation [d_o], info): the next episode, or with `seed` the first of that seed."""
        super().reset(seed=seed)
        if options:
            raise ConfigError(f"reset options are not supported, got {options!r}")
        if seed is not None or not self._seeded:  # never seeded: a seed from Gymnasium's np_random
            s = int(seed) if seed is not None else int(self.np_random.integers(2**31))
            self.torchrl_env.set_seed(s, static_seed=True)
            self._seeded = True
        self._td = self.torchrl_env.reset()
        return self._observation(self._td), {}

    def step(self, action):
        """(observation, reward, terminated, truncated, info) after one control period."""
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action)
        if a.dtype.kind not in "iuf" or a.shape != self.action_space.shape:
            raise ValueError(
                f"action of shape {a.shape} and dtype {a.dtype}; expected a real array of shape "
                f"{self.action_space.shape} in [-1, 1]"
            )
        td = self._td
        td.set("action", torch.as_tensor(a, dtype=torch.float32).reshape(1, -1))
        nxt = self.torchrl_env.step(td).get("next")
        td.del_("next")
        self._td = nxt
        info = {
            "reward_terms": {name: float(nxt["reward_terms", name]) for name in self.legged.term_names},
            "forward_velocity": float(nxt["forward_velocity"]),
            "unstable": bool(nxt["unstable"]),
        }
        return (
            self._observation(nxt),
            float(nxt["reward"]),
            bool(nxt["terminated"]),
            bool(nxt["truncated"]),
            info,
        )

    def render(self):
        """The current frame uint8 [height, width, 3] (render_mode "rgb_array"), else None."""
        if self.render_mode is None:
            gymnasium.logger.warn('render() without a render_mode: make the env with render_mode="rgb_array"')
            return None
        return self.legged.render(self.height, self.width)[0]

    def close(self):
        self.torchrl_env.close()

    @staticmethod
    def _observation(td) -> np.ndarray:
        return td["observation"].reshape(-1).numpy().copy()


for _id, _task in IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point="muscoord.gym:MuscoordEnv", kwargs={"task": _task})
