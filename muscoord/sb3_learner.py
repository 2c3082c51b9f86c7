"""stable-baselines3's SAC on the Gymnasium env: `python -m runners.train algo=sb3_sac ...`.

The paper's own learner as an option beside the TorchRL SAC of `muscoord.training`, with
the SPEC §7 settings of conf/algo/sb3_sac.yaml (256x256 ReLU, Adam 3e-4, batch 256, τ
0.005, one gradient step after each env step, 1000 warm-up frames, automatic entropy
tuning, γ = 1 - c_ν/ν_c). It trains on `muscoord.gym.MuscoordEnv` (one env: num_envs=1),
whose episodes are those of the TorchRL run of the same seed, and leaves the same run
folder:

- config.yaml (the resolved config with `algo.name: sb3_sac`, plus provenance);
- metrics.csv with the columns of `muscoord.training.metric_columns`, one row per
  `metrics_interval` frames (as a pack's; SB3 always takes one gradient step after each env
  step, whatever `frames_per_batch`); losses are SB3's (loss_qvalue = its critic loss, loss_alpha =
  its entropy-coefficient loss, alpha = its entropy coefficient), averaged over the row's
  updates; `entropy` stays empty (SB3 does not compute it);
- checkpoint.pt (and checkpoint.prev.pt), atomic: SB3's own zip of the model (`sb3_model`,
  bytes: `SAC.load(io.BytesIO(...))` reads it), the pickled replay buffer, RNG states and
  the frame and episode counters;
- results.json from `muscoord.evaluation.evaluate` on the same fresh terrains as a TorchRL
  run of that seed, with `algo: sb3_sac`.

Biped: every transition is also stored mirrored (`MirroredReplayBuffer`, the replay
buffer's `add` hook). A resume continues from the checkpoint's frame with a new episode
(SB3 restarts its env), so it is not bit-identical to an uninterrupted run. A folder of
a TorchRL run is refused (its config differs in `algo`), and the other way round.
"""

from __future__ import annotations

import io
import logging
import math
import pickle
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs.utils import ExplorationType, exploration_type

from muscoord.checkpoint import (CheckpointError, load_checkpoint, remove_stale_temps, replay_capacity,
                                 save_checkpoint, write_atomic)
from muscoord.config import ConfigError
from muscoord.evaluation import eval_seeds, evaluate, upper_bound
from muscoord.loggers import close_logger, make_logger
from muscoord.make import build_env
from muscoord.metrics import MetricsFile
from muscoord.mirror import mirror_indices
from muscoord.provenance import provenance
from muscoord.stopping import RunStopped, StopSignals

try:  # the bench extra; without it run_sb3 says what to install
    from stable_baselines3.common.buffers import ReplayBuffer as _ReplayBuffer
except ImportError:
    _ReplayBuffer = object

log = logging.getLogger("muscoord.training")

NAME = "sb3_sac"
RESUME_KEYS = ("frames", "wall_time_s", "sb3_model", "rng", "train_episodes")
# SB3's logger keys -> metrics.csv columns
LOSS_KEYS = {"train/actor_loss": "loss_actor", "train/critic_loss": "loss_qvalue",
             "train/ent_coef_loss": "loss_alpha", "train/ent_coef": "alpha"}


def is_sb3(cfg: DictConfig) -> bool:
    """Whether cfg trains with this learner (algo=sb3_sac)."""
    return str(cfg.algo.get("name", "sac")) == NAME


def _import_sb3():
    try:
        import gymnasium  # noqa: F401
        import stable_baselines3
    except ModuleNotFoundError as err:
        raise ConfigError(f"algo=sb3_sac needs stable-baselines3 and gymnasium ({err.name} is not installed): "
                          'pip install "muscoord[sb3]"') from None
    return stable_baselines3


class MirroredReplayBuffer(_ReplayBuffer):
    """SB3's `ReplayBuffer` whose `add` also stores the left-right mirror of each transition
    (SPEC §7: legs swapped in observation, next observation and action; reward unchanged).
    obs_perm, action_perm: index lists from `muscoord.mirror.mirror_indices`."""

    def __init__(self, *args, obs_perm, action_perm, **kwargs):
        super().__init__(*args, **kwargs)
        self.obs_perm, self.action_perm = list(obs_perm), list(action_perm)

    def add(self, obs, next_obs, action, reward, done, infos):
        super().add(obs, next_obs, action, reward, done, infos)
        op, ap = self.obs_perm, self.action_perm
        super().add(obs[..., op], next_obs[..., op], action[..., ap], reward, done, infos)


def sb3_policy(model):
    """Our evaluation's policy (td -> td with `action`) from SB3's actor: the mean action
    under a deterministic exploration type (as `evaluate` sets), else a sample."""
    actor, device = model.actor, model.device

    def act(td):
        det = exploration_type() in (ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN)
        obs = td["observation"]
        with torch.no_grad():
            action = actor(obs.to(device), deterministic=det)
        td.set("action", action.to(device=obs.device, dtype=torch.float32))
        return td

    return act


def load_policy(run_dir, device="cpu"):
    """(config, policy, frames) of a run folder of either learner: an algo=sb3_sac run's SB3
    model as `sb3_policy`, any other through `muscoord.training.load_policy`.

    ConfigError (one line) for a folder without config.yaml or a readable checkpoint.
    """
    from muscoord import training as tr

    run_dir = Path(run_dir)
    config_path = run_dir / tr.CONFIG
    if not config_path.exists() or not is_sb3(OmegaConf.load(config_path)):
        return tr.load_policy(run_dir, device=device)
    sb3 = _import_sb3()
    try:
        loaded = load_checkpoint(run_dir / tr.CHECKPOINT, ("sb3_model", "frames"), map_location="cpu")
    except CheckpointError as err:
        raise ConfigError(str(err)) from None
    if loaded is None:
        raise ConfigError(f"{run_dir} is not a run folder with {tr.CONFIG} and {tr.CHECKPOINT}")
    state = loaded[0]
    cfg = OmegaConf.load(config_path)
    model = sb3.SAC.load(io.BytesIO(state["sb3_model"]), device=str(device))
    return cfg, sb3_policy(model), int(state["frames"])


def _model_bytes(model) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)  # SB3's zip: parameters, optimizers, entropy coefficient, counters
    return buffer.getvalue()


def run_sb3(cfg: DictConfig, run_dir: Path, stop: StopSignals, cleanup: ExitStack, on_accept=None) -> dict:
    """Train cfg with SB3's SAC in run_dir (locked by the caller); the results dict.

    The counterpart of `muscoord.pack.run_pack` (training.run_training calls it for algo=sb3_sac): same
    files, same evaluation, same signal and NaN handling.
    """
    from muscoord import training as tr  # its file helpers; imported here: training imports us

    sb3 = _import_sb3()
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import DummyVecEnv

    from muscoord.gym import MuscoordEnv

    if int(cfg.num_envs) != 1:
        raise ConfigError(f"algo=sb3_sac trains one env (SB3's SAC, train_freq=1); got num_envs={cfg.num_envs}: use num_envs=1")
    run_dir = Path(run_dir)
    ckpt_path, config_path = run_dir / tr.CHECKPOINT, run_dir / tr.CONFIG
    algo = cfg.algo
    device = tr.resolve_device(cfg.device)
    if algo.get("num_threads"):  # as muscoord.agent: else runners.train's cores / parallel jobs
        torch.set_num_threads(int(algo.num_threads))
    tr.seed_everything(int(cfg.seed), bool(cfg.deterministic))
    gym_env = MuscoordEnv.from_config(cfg)  # seeded by SB3 (seed=cfg.seed) at its first reset
    legged = gym_env.legged
    terms = list(legged.term_names)
    eval_env = build_env(cfg, num_envs=int(cfg.eval.episodes), seed=int(cfg.seed), device=device)
    total, warmup = int(cfg.total_frames), int(algo.warmup_frames)
    capacity = replay_capacity(total, 1, 1, mirrored=legged.is_biped, buffer_size=int(algo.buffer_size))
    buffer_kwargs = {}
    buffer_class = None
    if legged.is_biped:
        obs_perm, action_perm = mirror_indices(cfg.task, gym_env.torchrl_env.transform[0].kind, str(cfg.obs.name))
        buffer_class, buffer_kwargs = MirroredReplayBuffer, {"obs_perm": obs_perm, "action_perm": action_perm}
    venv = DummyVecEnv([lambda: gym_env])
    settings = dict(
        learning_rate=float(algo.lr), buffer_size=capacity, learning_starts=warmup, batch_size=int(algo.batch_size),
        tau=float(algo.tau), gamma=float(algo.gamma), train_freq=int(algo.train_freq),
        gradient_steps=int(algo.gradient_steps), ent_coef=algo.ent_coef,
        replay_buffer_class=buffer_class, replay_buffer_kwargs=buffer_kwargs,
        policy_kwargs={"net_arch": [int(h) for h in algo.hidden]}, seed=int(cfg.seed), device=str(device), verbose=0,
    )
    model = sb3.SAC("MlpPolicy", venv, **settings)
    if not config_path.exists():  # written once every part was built: bad values leave no folder behind
        saved = {**OmegaConf.to_container(cfg, resolve=True), "provenance": provenance()}
        yaml = OmegaConf.to_yaml(OmegaConf.create(saved)).encode()
        tr._write_or_stop(lambda: write_atomic(config_path, lambda f: f.write(yaml)))
    if on_accept is not None:
        on_accept()

    bound = upper_bound(legged.control_hz, float(cfg.task.episode_seconds), float(cfg.task.target_velocity))
    metrics = MetricsFile(run_dir / tr.METRICS, tr.metric_columns(terms))
    frames, wall_offset = 0, 0.0
    remove_stale_temps(run_dir)
    required = RESUME_KEYS + (("replay",) if cfg.checkpoint.replay_buffer else ())
    try:
        loaded = load_checkpoint(ckpt_path, required, map_location="cpu")
    except CheckpointError as err:
        log.error("%s", err)
        raise tr.TrainingError(str(err)) from None
    latest_readable = loaded is not None and loaded[1] == ckpt_path
    if loaded is not None:
        state, used = loaded
        if state.get("algo") != NAME:
            raise ConfigError(f"{used} is not a checkpoint of algo=sb3_sac; use another hydra.run.dir")
        model = sb3.SAC.load(io.BytesIO(state["sb3_model"]), env=venv, device=str(device))
        if "replay" in state:
            model.replay_buffer = pickle.loads(state["replay"])
        model._last_obs = None  # saved in SB3's zip: learn() would step on without a reset
        venv._reset_seeds()  # SAC.load seeded it again (seed=cfg.seed): its reset would restart at episode 0
        tr._set_rng_state(state["rng"])
        gym_env.reset(seed=int(cfg.seed))  # the run's episode stream, then on from its episode count
        legged._episode[:] = state["train_episodes"]
        frames, wall_offset = int(state["frames"]), float(state["wall_time_s"])
        metrics.truncate_after(frames)
        log.info("resuming %s from frame %d (%s)", run_dir, frames, used.name)
    elif metrics.path.exists():
        metrics.truncate_after(0)
    model.set_logger(Logger(folder=None, output_formats=[]))  # its values are read, not printed

    logger = make_logger(cfg, run_dir)
    cleanup.callback(close_logger, logger)
    eval_seed, final_seed = eval_seeds(int(cfg.seed), int(cfg.eval.seed_offset))[:2]
    start = time.perf_counter() - wall_offset
    run = _Bookkeeping(cfg, model, gym_env, eval_env, metrics, logger, stop, bound, terms, frames, start,
                       eval_seed, latest_readable, ckpt_path)

    class Callback(BaseCallback):
        def _on_step(self) -> bool:  # after each env step, before its transition is stored
            run.record_step(self.locals["rewards"][0], self.locals["dones"][0], self.locals["infos"][0])
            return not run.stopping

        def _on_rollout_start(self) -> None:  # the last step stored and its update done
            run.boundary(int(self.model.num_timesteps))

        def _on_training_end(self) -> None:
            run.boundary(int(self.model.num_timesteps))

    if frames < total:
        model.learn(total - frames, callback=Callback(), log_interval=None, reset_num_timesteps=frames == 0)
    run.close()
    frames = run.frames
    if stop.requested:
        msg = (f"stopped by {stop.name} at frame {frames}; checkpoint {ckpt_path} holds frame {run.last_ckpt_frames}; "
               f"run the same command again to resume from there")
        log.warning(msg)
        raise RunStopped(msg, stop.signum)

    # --- final evaluation on fresh terrain: the same terrains as a TorchRL run of this seed
    identity = {**tr.identity(cfg), "algo": NAME, "body_mass_kg": round(float(legged.body.model.body_mass.sum()), 4)}
    return tr.finish_run(cfg, sb3_policy(model), eval_env, final_seed, identity, run_dir, start=start,
                         last_ckpt_frames=run.last_ckpt_frames, logger=logger, frames=frames, label=" (sb3_sac)")


class _Bookkeeping:
    """What the TorchRL loop does between batches, at SB3's step boundaries: episode sums,
    metrics rows every metrics_interval frames, evaluations, checkpoints, the NaN stop and signals."""

    def __init__(self, cfg, model, gym_env, eval_env, metrics, logger, stop, bound, terms, frames, start,
                 eval_seed, latest_readable, ckpt_path):
        from tqdm.auto import tqdm

        from muscoord import training as tr

        self.tr, self.cfg, self.model, self.gym_env, self.eval_env = tr, cfg, model, gym_env, eval_env
        self.metrics, self.logger, self.stop, self.bound, self.terms = metrics, logger, stop, bound, terms
        self.frames, self.start, self.eval_seed, self.ckpt_path = frames, start, eval_seed, ckpt_path
        self.latest_readable = latest_readable
        self.last_ckpt_frames = frames if latest_readable or ckpt_path.exists() else None
        self.stopping = False
        self.total = int(cfg.total_frames)
        self.per_row = int(cfg.get("metrics_interval") or cfg.frames_per_batch)
        self.next_row = (frames // self.per_row + 1) * self.per_row
        self.next_eval = (frames // cfg.eval.interval + 1) * cfg.eval.interval
        self.next_ckpt = (frames // cfg.checkpoint.interval + 1) * cfg.checkpoint.interval
        self.episode = {"return": 0.0, **{t: 0.0 for t in terms}}
        self.finished = []  # (return, unstable, {term: sum}) of episodes ended since the last row
        self.losses = {k: [] for k in LOSS_KEYS.values()}
        self.updates = model._n_updates
        self.bar = tqdm(total=self.total, initial=frames, disable=not cfg.progress, unit="frame",
                        desc=str(cfg.run_name), dynamic_ncols=True)

    def record_step(self, reward, done, info) -> None:
        ep = self.episode
        ep["return"] += float(reward)
        for t in self.terms:
            ep[t] += info["reward_terms"][t]
        if done:
            self.finished.append((ep["return"], bool(info["unstable"]), {t: ep[t] for t in self.terms}))
            self.episode = {"return": 0.0, **{t: 0.0 for t in self.terms}}

    def boundary(self, frames: int) -> None:
        """After frame `frames` was stored and its update (past the warm-up) taken."""
        if self.stopping or frames <= self.frames:  # stopping: the step that ended learn() is not kept
            return
        self.frames = frames
        model = self.model
        if model._n_updates > self.updates:
            self.updates = model._n_updates
            values = model.logger.name_to_value
            for key, column in LOSS_KEYS.items():
                if key in values:
                    self.losses[column].append(float(values[key]))
            bad = [c for c, v in self.losses.items() if v and not math.isfinite(v[-1])]
            if bad:
                kept = f"frame {self.last_ckpt_frames}" if self.last_ckpt_frames is not None else "none"
                msg = (f"non-finite {', '.join(bad)} at frame {frames}; stopped. Last good checkpoint: "
                       f"{kept} ({self.ckpt_path}), kept unchanged.")
                log.error(msg)
                self.bar.close()
                raise self.tr.TrainingError(msg)
        if frames >= self.next_row or frames >= self.total:
            self._row(frames)
            self.next_row += self.per_row
        if frames >= self.next_ckpt or frames >= self.total:
            self.checkpoint()
            self.next_ckpt += self.cfg.checkpoint.interval
        if self.stop.requested and not self.stopping:
            if self.last_ckpt_frames != frames:
                self.checkpoint()
            self.stopping = True  # the next step's callback ends learn()

    def _row(self, frames: int) -> None:
        cfg, tr = self.cfg, self.tr
        wall = time.perf_counter() - self.start
        row = {"frames": frames, "wall_time_s": round(wall, 3), "fps": round(frames / max(wall, 1e-9), 2)}
        row.update({k: float(np.mean(v)) for k, v in self.losses.items() if v})
        self.losses = {k: [] for k in LOSS_KEYS.values()}
        if self.finished:
            returns = np.array([f[0] for f in self.finished])
            unstable = sum(f[1] for f in self.finished)
            row.update(episodes=len(self.finished), unstable_episodes=unstable, train_return=float(returns.mean()),
                       train_normalized_return=float(returns.mean()) / self.bound)
            if unstable:
                log.warning("%d training episode(s) ended with an unstable simulation by frame %d "
                            "(terminated, counted in metrics.csv unstable_episodes)", unstable, frames)
            for t in self.terms:
                row[f"train_{t}"] = float(np.mean([f[2][t] for f in self.finished]))
            self.finished = []
        if frames >= self.next_eval:
            self.eval_env.set_seed(self.eval_seed)  # the same evaluation terrains every time
            ev = evaluate(sb3_policy(self.model), self.eval_env, int(cfg.eval.episodes))
            row.update(eval_return=ev["return_mean"], eval_normalized_return=ev["normalized_return_mean"],
                       eval_return_std=ev["return_std"], eval_success_rate=ev["success_rate"],
                       eval_forward_speed=ev["forward_speed_mean"])
            self.next_eval += cfg.eval.interval
        tr._write_or_stop(lambda: self.metrics.append(row), path=self.metrics.path)
        if self.logger is not None:
            for key, value in row.items():
                if key != "frames" and value != "":
                    self.logger.log_scalar(key, value, step=frames)
        self.bar.update(frames - self.bar.n)

    def checkpoint(self) -> None:
        tr, frames = self.tr, self.frames
        state = {
            "algo": NAME,
            "frames": frames,
            "wall_time_s": time.perf_counter() - self.start,
            "sb3_model": _model_bytes(self.model),
            "rng": tr._rng_state(),
            "train_episodes": self.gym_env.legged._episode.copy(),
            "config": OmegaConf.to_container(self.cfg, resolve=True),
        }
        if self.cfg.checkpoint.replay_buffer:
            state["replay"] = pickle.dumps(self.model.replay_buffer, protocol=pickle.HIGHEST_PROTOCOL)
        tr._write_or_stop(lambda: save_checkpoint(state, self.ckpt_path, keep_previous=self.latest_readable),
                          f"checkpoint at frame {frames} not written: ")
        self.last_ckpt_frames, self.latest_readable = frames, True

    def close(self) -> None:
        self.bar.close()
