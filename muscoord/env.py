"""The batched MuJoCo env of one body: impedance commands in, physics out (docs/experiment.md §2, §3, §6).

`LeggedEnv` is a TorchRL `EnvBase` with `batch_size=[num_envs]`. Its action, under the
key `command`, is the *physical* impedance command of every env, [num_envs, n_joints + n_pairs]:
θ_eq per joint (rad) then k per muscle pair (Nm/rad; monoarticular pairs in joint
order, then biarticular ones). Controllers (`muscoord.controllers`) map the policy's
normalized action onto it; observation conditions (`muscoord.observations`) build
what the policy sees from the `state` it emits. The env knows neither.

Why not `torchrl.envs.custom.mujoco.MujocoEnv`: its `mujoco` backend runs one env
per process (batching through SerialEnv/ParallelEnv), keeps one model for all envs
(our terrain and impedances are per env) and returns only the state after
`frame_skip` substeps, while the rewards here need every substep. We follow its
specs (`done`/`terminated`/`truncated` of shape [num_envs, 1]) and partial resets
(`_reset` masks), and run the substeps with `mujoco.batch.Batch`: the N_step
substeps of all envs in MuJoCo's C code on a thread pool, recording the sensors of
each substep, bit-identical at any thread count.

Per control step the env
- writes each pair's servo gains (kp = k, kv = d = sqrt(c_kd k)) into its env's
  model and holds the controls A θ_eq for N_step = sim_hz / control_hz substeps;
- reads, per substep, the joint angles, velocities and the torque MuJoCo applied
  (sensors evaluated by mj_step before it integrates, so each torque sits with the
  state it was computed from) and, on the biped, whether each shank touches ground;
- emits `state` s_t [num_envs, n_state] (qpos without x, qvel clipped, as Hopper-v4),
  `reward` and each `reward_terms` entry [num_envs, 1], `forward_velocity` (m/s, mean
  over the period), `unstable`, and with `record_substeps` the trace
  `substeps/{joint_angle, joint_velocity, joint_torque}` [num_envs, N_step, n_joints]
  (biped also `substeps/ground_contact` [num_envs, N_step, 2], left and right shank), and
  `substeps/qpos` [num_envs, N_step, nq], MuJoCo's full qpos after each substep (rendering).

A simulation that goes unstable (a MuJoCo warning, an error, or a non-finite state)
ends its episode as terminated with `unstable` set, its outputs zeroed; the other
envs go on.
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Sequence

import mujoco
import numpy as np
import torch
from mujoco import batch as mjbatch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from muscoord.bodies import compile_model, terrain_heights
from muscoord.config import ConfigError, check_control_hz
from muscoord.muscles import damping, incidence_matrix
from muscoord.rendering import FrameRenderer

SUBSTEP_KEYS = ("joint_angle", "joint_velocity", "joint_torque")
MONOPED_TERMS = ("healthy", "forward", "ctrl", "knee")
BIPED_TERMS = ("healthy", "forward", "ctrl_left", "ctrl_right", "cross", "ground")

# Reductions as the ufunc methods that ndarray.sum/min/any/all call through a Python
# wrapper each: the step calls them directly (axis first; None for the whole array).
_sum, _min = np.add.reduce, np.minimum.reduce
_any, _all = np.logical_or.reduce, np.logical_and.reduce


def _seed_value(value, what: str) -> int:
    """An integer seed >= 0 as int, or ConfigError naming the value."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ConfigError(f"{what} must be an integer >= 0 (or a list of them, one per env), got {value!r}")
    return int(value)


class LeggedEnv(EnvBase):
    """A batch of `num_envs` monopeds or bipeds (per `task`) stepped at `control_hz`.

    Args:
        task: a task config (conf/task/*.yaml).
        control_hz: ν_c, a divisor of task.sim_hz (600).
        num_envs: batch size (>= 1).
        seed: an int, or a list of num_envs ints (one seed per env: packed runs). With
            an int, episode e of env i draws terrain and initial noise from
            `np.random.default_rng([seed, i, e])`; with a list, from
            `default_rng([seed[i], 0, e])`, what env 0 of a 1-env env of seed[i] draws.
        flat: flat ground instead of the uneven height field.
        record_substeps: also emit the per-substep trace.
        num_threads: threads for the substeps (default: min(num_envs, CPUs)).
        device: torch device of the outputs.
    """

    def __init__(
        self,
        task,
        *,
        control_hz: int,
        num_envs: int = 1,
        seed: int | list[int] = 0,
        flat: bool = False,
        record_substeps: bool = False,
        num_threads: int | None = None,
        device: str | torch.device = "cpu",
    ):
        if not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool) or num_envs < 1:
            raise ConfigError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        num_envs = int(num_envs)
        self.task = task
        self.sim_hz = int(task.sim_hz)
        self.control_hz = check_control_hz(control_hz, self.sim_hz)
        self.n_step = self.sim_hz // self.control_hz
        self.max_steps = int(round(float(task.episode_seconds) * self.control_hz))
        self.flat = bool(flat)
        self.record_substeps = bool(record_substeps)
        super().__init__(batch_size=torch.Size([num_envs]), device=device)

        self.body = compile_model(task, flat=self.flat)
        body = self.body
        self.joints = body.joints
        self.n_joints, self.n_pairs = body.n_joints, body.n_pairs
        self.incidence = incidence_matrix(body.pairs, self.n_joints)
        self.is_biped = task.name == "biped"
        self.term_names = BIPED_TERMS if self.is_biped else MONOPED_TERMS
        self.n_state = (body.model.nq - 1) + body.model.nv

        self.models = [copy.copy(body.model) for _ in range(num_envs)]
        threads = num_threads or min(num_envs, os.cpu_count() or 1)
        self.batch = mjbatch.Batch(body.model, nsim=num_envs, nthread=int(threads))
        self.batch.set_models(self.models)
        self._qpos = self.batch.bind("qpos")
        self._qvel = self.batch.bind("qvel")
        self._ctrl = self.batch.bind("ctrl")  # held over a control period: A θ_eq
        self._incidence_t = np.ascontiguousarray(self.incidence.T)
        # views of each env's servo gains: kp = gainprm[:, 0], [-kp, -kv] = biasprm[:, 1:3]
        self._gains = [(m.actuator_gainprm[:, 0], m.actuator_biasprm[:, 1:3]) for m in self.models]
        self._bias = np.empty((num_envs, self.n_pairs, 2))  # scratch: [-k, -d] per pair, copied into _gains
        self._site_xpos = self.batch.bind("site_xpos") if self.is_biped else None
        self._record = {
            "sensordata": np.empty((num_envs, self.n_step, body.model.nsensordata))
        }
        if self.record_substeps:  # the full pose after each substep, for rendering
            self._record["qpos"] = np.empty((num_envs, self.n_step, body.model.nq))
        self._record_items = tuple(self._record)
        self._warnings = self.batch.warning[:, :, 1]  # live: MuJoCo's warning counts per env ((lastinfo, number) pairs)
        self._command_shape = torch.Size([num_envs, self.n_joints + self.n_pairs])
        self._on_cpu = self.device is None or self.device.type == "cpu"

        self._episode = np.zeros(num_envs, dtype=np.int64)
        self._set_seed(seed)  # also sets _streams
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._foot_order = np.zeros(num_envs)  # hysteretic order of the shank tips: +1 left ahead, -1 right, 0 none yet
        self.cross_margin = float(task.cross_margin) if self.is_biped else None  # δ of r_cross, m
        muscles = task.muscles
        self.c_kd = float(muscles.c_kd)
        self.k_limit = max(float(muscles.k_max), float(muscles.fixed_k_max))
        self.theta_eq_range = np.deg2rad(
            np.array([list(task.theta_eq_deg[j]) for j in self.joints], dtype=np.float64)
        )
        # Plain floats: OmegaConf attribute access costs microseconds on the hot path.
        self.target_velocity = float(task.target_velocity)
        self.qvel_clip = float(task.qvel_clip)
        self.init_noise = float(task.init_noise)  # read once: a reset is per episode, OmegaConf is slow
        self.terrain_max_height = float(task.terrain.max_height) if self.body.terrain_samples else None
        self.weights = {k: float(v) for k, v in task.reward.items()}
        # open intervals on (z, φ_b) = qpos[1:3]: [low, high] rows of m and rad
        (self._healthy_low, self._healthy_high) = np.array(
            [list(task.healthy.z), list(np.deg2rad(list(task.healthy.pitch_deg)))], dtype=np.float64
        ).T
        self.knee = self.joints.index("knee") if "knee" in self.joints else None
        self.legs = {
            side: [i for i, j in enumerate(self.joints) if j.endswith(side)]
            for side in ("left", "right")
        }
        self._frame_renderer = None  # render(): made on the first call
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, nj, npairs = self.batch_size[0], self.n_joints, self.n_pairs
        dev = self.device
        low = np.concatenate([self.theta_eq_range[:, 0], np.zeros(npairs)])
        high = np.concatenate([self.theta_eq_range[:, 1], np.full(npairs, self.k_limit)])
        self.full_action_spec = Composite(
            command=Bounded(
                low=torch.as_tensor(low, dtype=torch.float32).expand(B, -1).clone(),
                high=torch.as_tensor(high, dtype=torch.float32).expand(B, -1).clone(),
                shape=(B, nj + npairs),
                dtype=torch.float32,
                device=dev,
            ),
            shape=(B,),
            device=dev,
        )
        col = (B, 1)
        obs = Composite(
            state=Unbounded((B, self.n_state), dtype=torch.float32, device=dev),
            forward_velocity=Unbounded(col, dtype=torch.float32, device=dev),
            unstable=Binary(n=1, shape=col, dtype=torch.bool, device=dev),
            reward_terms=Composite(
                {k: Unbounded(col, dtype=torch.float32, device=dev) for k in self.term_names},
                shape=(B,),
                device=dev,
            ),
            shape=(B,),
            device=dev,
        )
        if self.record_substeps:
            substeps = {
                k: Unbounded((B, self.n_step, nj), dtype=torch.float32, device=dev)
                for k in SUBSTEP_KEYS
            }
            substeps["qpos"] = Unbounded((B, self.n_step, self.body.model.nq), dtype=torch.float32, device=dev)
            if self.is_biped:
                legs = len(self.legs)
                substeps["ground_contact"] = Binary(
                    n=legs, shape=(B, self.n_step, legs), dtype=torch.bool, device=dev
                )
            obs["substeps"] = Composite(substeps, shape=(B,), device=dev)
        self.observation_spec = obs
        self.reward_spec = Unbounded(col, dtype=torch.float32, device=dev)
        self.full_done_spec = Composite(
            done=Binary(n=1, shape=col, dtype=torch.bool, device=dev),
            terminated=Binary(n=1, shape=col, dtype=torch.bool, device=dev),
            truncated=Binary(n=1, shape=col, dtype=torch.bool, device=dev),
            shape=(B,),
            device=dev,
        )

    # ------------------------------------------------------------------ helpers
    @property
    def num_envs(self) -> int:
        return self.batch_size[0]

    def state_from_physics(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """s = [qpos without x, clip(qvel)]: float32 [B, n_state] (experiment §5), from [B, nq], [B, nv]."""
        nq1, clip = qpos.shape[-1] - 1, self.qvel_clip
        state = np.empty((qpos.shape[0], self.n_state), dtype=np.float32)
        state[:, :nq1] = qpos[:, 1:]
        np.minimum(np.maximum(qvel, -clip), clip, out=state[:, nq1:], casting="same_kind")
        return state

    def _tensor(self, array, dtype=torch.float32) -> torch.Tensor:
        return torch.as_tensor(np.ascontiguousarray(array), dtype=dtype).to(self.device)

    def _tip_separation(self, ids=None) -> np.ndarray:
        """d = x_left_tip - x_right_tip (m) of the shank tips at the current state of envs `ids` (None: all)."""
        self.batch.forward(ids, stage=mujoco.mjtStage.mjSTAGE_POS)
        xpos = self._site_xpos if ids is None else self._site_xpos[ids]
        tips = xpos[:, list(self.body.tip_sites), 0]
        return tips[:, 0] - tips[:, 1]

    def _hysteretic_order(self, d: np.ndarray, order: np.ndarray) -> np.ndarray:
        """The fore-aft order of the feet after a separation d [B] (m), from the last order [B].

        +1 (left ahead) once d > δ, -1 (right ahead) once d < -δ, else the last order,
        δ = task.cross_margin (experiment §6). 0 means no order yet: a reset with |d| <= δ
        (legs together) has none, and the first order taken after it is not a flip.
        """
        margin = self.cross_margin
        return np.where(d > margin, 1.0, np.where(d < -margin, -1.0, order))

    # ------------------------------------------------------------------ reset
    def _set_seed(self, seed: int | list[int] | None) -> None:
        """Set the episode streams (see the class docstring) and restart every episode count."""
        if seed is None:
            return
        n = self.num_envs
        if isinstance(seed, (Sequence, np.ndarray)) and not isinstance(seed, str):  # one per env
            seeds = [_seed_value(s, "seed") for s in seed]
            if len(seeds) != n:
                raise ConfigError(f"seed list {list(seed)!r} has {len(seeds)} seeds for {n} envs; give one per env or one int")
            self._streams = [(s, 0) for s in seeds]  # env i: default_rng([seeds[i], 0, e])
        else:
            s = _seed_value(seed, "seed")
            self._streams = [(s, i) for i in range(n)]  # env i: default_rng([seed, i, e])
        self._episode[:] = 0

    def set_seed(self, seed: int | list[int] | None = None, static_seed: bool = False):
        """EnvBase.set_seed, also for a list of per-env seeds (returned as given)."""
        if seed is not None and not isinstance(seed, (int, np.integer)):
            self._set_seed(seed)
            return seed
        return super().set_seed(seed, static_seed=static_seed)

    def _new_episode(self, ids: np.ndarray) -> None:
        model = self.body.model
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE.value)
        noise = self.init_noise
        for i in ids:
            seed, stream = self._streams[i]
            rng = np.random.default_rng([seed, stream, int(self._episode[i])])
            self._episode[i] += 1
            if self.body.terrain_samples:
                max_h = self.terrain_max_height
                h = terrain_heights(rng, self.body.terrain_samples, max_h)
                self.models[i].hfield_data[:] = np.tile(h / max_h, 2)
            self._qpos[i] = model.qpos0 + rng.uniform(-noise, noise, model.nq)
            self._qvel[i] = rng.uniform(-noise, noise, model.nv)
        self._steps[ids] = 0
        if self.is_biped:  # the order at reset is the first reference (0 with the legs within δ)
            self._foot_order[ids] = self._hysteretic_order(self._tip_separation(ids), np.zeros(len(ids)))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.num_envs
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            ids = np.arange(B)
        else:
            ids = np.flatnonzero(mask.reshape(B).cpu().numpy())
        if len(ids):
            self._new_episode(ids)
        zeros = torch.zeros((B, 1), dtype=torch.float32, device=self.device)
        false = torch.zeros((B, 1), dtype=torch.bool, device=self.device)
        out = {
            "state": self._tensor(self.state_from_physics(self._qpos, self._qvel)),
            "forward_velocity": zeros.clone(),
            "unstable": false.clone(),
            "reward_terms": {k: zeros.clone() for k in self.term_names},
            "done": false.clone(),
            "terminated": false.clone(),
            "truncated": false.clone(),
        }
        if self.record_substeps:
            out["substeps"] = self.observation_spec["substeps"].zero()
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    # ------------------------------------------------------------------ render
    def render(self, height: int = 240, width: int = 320) -> np.ndarray:
        """Frames uint8 [num_envs, height, width, 3] of every env's current pose and terrain.

        From each body's tracking side camera, through `muscoord.rendering.FrameRenderer`
        (the renderer of the Gymnasium env and of `runners.analyze` too). TorchRL's
        `PixelRenderTransform` calls it to put `pixels` in each step, for `VideoRecorder`.
        Without an offscreen GL backend it raises `muscoord.rendering.RendererUnavailable`
        (a ConfigError) naming MUJOCO_GL=egl|osmesa and the system package to install.
        """
        renderer = self._frame_renderer
        if renderer is None or (renderer.height, renderer.width) != (height, width):
            if renderer is not None:
                renderer.close()
            renderer = self._frame_renderer = FrameRenderer(self.body.model, height, width)
        frames = np.empty((self.num_envs, renderer.height, renderer.width, 3), dtype=np.uint8)
        for i, model in enumerate(self.models):
            renderer.frame(model, self._qpos[i], out=frames[i])
        return frames

    # ------------------------------------------------------------------ step
    # The step is the hot path: at 20 Hz it runs every 30 substeps (~0.7 ms of physics),
    # so it works on small numpy arrays and makes each output tensor with one
    # torch.from_numpy (a torch slice or split costs several times more).

    def _check_command(self, command: torch.Tensor) -> np.ndarray:
        if command.shape != self._command_shape:
            raise ValueError(
                f"impedance command of shape {tuple(command.shape)}; expected {tuple(self._command_shape)} "
                f"= [num_envs, {self.n_joints} θ_eq + {self.n_pairs} pair stiffnesses]"
            )
        if command.requires_grad or not command.is_cpu:
            command = command.detach().cpu()
        cmd = command.numpy().astype(np.float64)
        if not math.isfinite(_sum(cmd, None)):  # NaN and ±inf reach the sum
            raise ValueError(f"impedance command holds NaN or inf: {cmd.tolist()}")
        if _min(cmd[:, self.n_joints :], None) < 0:
            raise ValueError(f"pair stiffness must be >= 0 Nm/rad, got {cmd[:, self.n_joints:].tolist()}")
        return cmd

    def _set_impedance(self, cmd: np.ndarray) -> None:
        """Servo gains kp = k, kv = d of every pair and controls A θ_eq, from cmd [B, nj + np]."""
        k = cmd[:, self.n_joints :]
        bias = self._bias  # biasprm[:, 1:3] = [-k, -d], written in place
        np.negative(k, out=bias[:, :, 0])
        np.negative(damping(k, self.c_kd, out=bias[:, :, 1]), out=bias[:, :, 1])
        for (kp, kv), k_i, bias_i in zip(self._gains, k, bias):
            kp[:] = k_i
            kv[:] = bias_i
        np.matmul(cmd[:, : self.n_joints], self._incidence_t, out=self._ctrl)

    def _rollout(self) -> np.ndarray:
        """Run N_step substeps of every env, recording sensors; unstable envs [B] (bool)."""
        warnings = self._warnings
        before = _sum(warnings, -1)
        failed = None
        try:  # controls are held: ctrl stays as _set_impedance wrote it
            self.batch.rollout(self.n_step, control=None, record=self._record_items, out=self._record)
        except mjbatch.SimulationError as err:
            failed = err.ids
        # MuJoCo warns (and stops stepping that env) on a NaN or diverging state; a
        # non-finite state its checks have not seen yet (the last substep's) is unstable too.
        unstable = _sum(warnings, -1) > before
        state = self.batch.state
        if not math.isfinite(_sum(state, None)):
            unstable |= ~np.isfinite(state.sum(-1))
        if failed is not None:
            unstable[failed] = True
        return unstable

    def _reward_terms(self, trace: np.ndarray, velocity: np.ndarray, healthy: np.ndarray, out: np.ndarray) -> None:
        """Each term of self.term_names (experiment §6) into its row of out [n_terms, B], from the
        sensor trace [B, N, ns], the mean forward velocity [B] (m/s) and healthy [B] (bool)."""
        s, w, vd, n = self.body.sensors, self.weights, self.target_velocity, self.n_step
        out[0] = healthy
        np.subtract(vd, np.abs(velocity - vd), out=out[1])  # v up to vd, then 2 vd - v
        torque = trace[:, :, s["torque"]]
        if not self.is_biped:
            np.multiply(_sum(np.square(torque), (1, 2)), -w["ctrl_weight"] / n, out=out[2])
            knee_out = trace[:, :, s["angle"].start + self.knee] > 0
            np.multiply(_sum(knee_out, -1), -w["knee_weight"] / n, out=out[3])
            return
        torque_sq = _sum(np.square(torque), 1)  # [B, nj]: Σ_substeps τ²
        for row, idx in enumerate(self.legs.values(), start=2):
            np.multiply(_sum(torque_sq[:, idx], -1), -w["ctrl_weight"] / n, out=out[row])
        last = self._foot_order
        order = self._hysteretic_order(self._tip_separation(), last)
        flipped = (last != 0) & (order != last)
        last[:] = order
        np.multiply(flipped, w["cross_weight"] * self.control_hz, out=out[4])
        airborne = ~_any(trace[:, :, s["ground"]] > 0, -1)  # [B, N]: both shanks off the ground
        np.multiply(_sum(airborne, -1), -w["ground_weight"] / n, out=out[5])

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._set_impedance(self._check_command(tensordict.get("command")))
        qpos, qvel = self._qpos, self._qvel
        x_start = qpos[:, 0].copy()
        unstable = self._rollout()
        np.add(self._steps, 1, out=self._steps)  # in place: EnvBase is an nn.Module, whose setattr is slow

        # scalars [n_terms + 2, B, 1]: each term, then reward (their sum) and forward velocity
        nt = len(self.term_names)
        scalars = np.empty((nt + 2, self.num_envs, 1), dtype=np.float32)
        velocity = (qpos[:, 0] - x_start) * self.control_hz  # m/s, mean over the period
        scalars[nt + 1, :, 0] = velocity
        z_pitch = qpos[:, 1:3]
        healthy = _all((self._healthy_low < z_pitch) & (z_pitch < self._healthy_high), -1)
        state = self.state_from_physics(qpos, qvel)
        broken = _any(unstable, None)
        if broken:
            healthy &= ~unstable
        self._reward_terms(self._record["sensordata"], velocity, healthy, out=scalars[:nt, :, 0])
        if broken:
            scalars[:, unstable] = 0.0
            state[unstable] = 0.0
        _sum(scalars[:nt], 0, out=scalars[nt])
        # flags [4, B, 1]: unstable, done, terminated (not healthy), truncated (time limit)
        flags = np.empty((4, self.num_envs, 1), dtype=bool)
        flags[0, :, 0] = unstable
        np.logical_not(healthy, out=flags[2, :, 0])
        np.logical_and(self._steps >= self.max_steps, healthy, out=flags[3, :, 0])
        np.logical_or(flags[2], flags[3], out=flags[1])

        tensor = torch.from_numpy if self._on_cpu else self._tensor_of
        out = {
            "state": tensor(state),
            "reward": tensor(scalars[nt]),
            "forward_velocity": tensor(scalars[nt + 1]),
            "reward_terms": self._unsafe_td(
                {name: tensor(scalars[i]) for i, name in enumerate(self.term_names)}
            ),
            "unstable": tensor(flags[0]),
            "done": tensor(flags[1]),
            "terminated": tensor(flags[2]),
            "truncated": tensor(flags[3]),
        }
        if self.record_substeps:
            trace, s = self._record["sensordata"], self.body.sensors
            substeps = {
                "joint_angle": self._tensor(trace[:, :, s["angle"]]),
                "joint_velocity": self._tensor(trace[:, :, s["velocity"]]),
                "joint_torque": self._tensor(trace[:, :, s["torque"]]),
                "qpos": self._tensor(self._record["qpos"]),
            }
            if self.is_biped:
                substeps["ground_contact"] = self._tensor(trace[:, :, s["ground"]] > 0, torch.bool)
            out["substeps"] = self._unsafe_td(substeps)
        return self._unsafe_td(out)

    def _tensor_of(self, array: np.ndarray) -> torch.Tensor:
        """A numpy array this step made as a tensor on self.device (not the CPU)."""
        return torch.from_numpy(array).to(self.device)

    def _unsafe_td(self, entries: dict) -> TensorDict:
        """A TensorDict of tensors (and TensorDicts) we built with the right batch size and device.

        Skips TensorDict's per-entry validation, which costs more per control step
        than all the reward maths (tensordict's own fast path, used by TorchRL).
        """
        return TensorDict._new_unsafe(entries, batch_size=self.batch_size, device=self.device, nested=False)
