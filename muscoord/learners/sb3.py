"""stable-baselines3's SAC on the Gymnasium env: `python -m runners.train algo=sb3_sac ...`.

The paper's own learner as an option beside the packed SAC, with the docs/experiment.md §7 settings of
conf/algo/sb3_sac.yaml (256x256 ReLU, Adam 3e-4, batch 256, τ 0.005, one gradient step
after each env step, 1000 warm-up frames, automatic entropy tuning, γ = 1 - c_ν/ν_c). It
trains one seed on `muscoord.gym.MuscoordEnv` (num_envs=1), whose episodes are those of the
packed run of the same seed. This module is SB3 glue only: the run folder, its metrics rows,
their cadence, the NaN stop and the end are muscoord.rundir's and muscoord.bookkeeping's,
as for the packed learner; a callback feeds them at SB3's step boundaries.

What differs in its folder: metrics.csv's losses are SB3's (loss_qvalue = its critic loss,
loss_alpha = its entropy-coefficient loss, alpha = its entropy coefficient; `entropy` is
derived from the last two, `sb3_entropy`); checkpoint.pt holds SB3's own zip of the model
(`sb3_model`, bytes), the pickled replay buffer, RNG states and the frame and episode
counters; results.json has `algo: sb3_sac`. Biped: every transition is also stored
mirrored (`MirroredReplayBuffer`). A resume continues from the checkpoint's frame with a
new episode (SB3 restarts its env), so it is not bit-identical to an uninterrupted run.
"""

from __future__ import annotations

import io
import logging
import math
import pickle
import random
import time

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs.utils import ExplorationType, exploration_type

from muscoord.bookkeeping import TRAINING, RunRecord, numpy_mean, progress_bar
from muscoord.checkpoint import CheckpointError, load_checkpoint, replay_capacity, save_checkpoint
from muscoord.checks import identity
from muscoord.config import ConfigError
from muscoord.evaluation import eval_seeds, evaluate, upper_bound
from muscoord.learners.precision import record_precision
from muscoord.make import build_env
from muscoord.mirror import mirror_indices
from muscoord.rundir import CHECKPOINT, RUN_LOG, RunFolder, TrainingError
from muscoord.stopping import RunStopped, StopSignals
from muscoord.threads import eval_threads, torch_threads

try:  # the sb3 extra (stable-baselines3, gymnasium); without it `require_sb3` says what to install
    from stable_baselines3.common.buffers import ReplayBuffer as _ReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import DummyVecEnv

    from muscoord.gym import MuscoordEnv
except ImportError:
    _ReplayBuffer = BaseCallback = object

NAME = "sb3_sac"
PRECISION_REASON = "algo=sb3_sac: SB3's SAC trains in fp32 (algo.precision is the packed learner's)"
log = logging.getLogger(RUN_LOG)
RESUME_KEYS = ("frames", "wall_time_s", "sb3_model", "rng", "train_episodes")
# SB3's logger keys -> metrics.csv columns
LOSS_KEYS = {"train/actor_loss": "loss_actor", "train/critic_loss": "loss_qvalue",
             "train/ent_coef_loss": "loss_alpha", "train/ent_coef": "alpha"}
ENTROPY_MIN_LOG_ALPHA = 1e-3  # |log α| below it (α = 1 at the first updates): no entropy for that update


def sb3_entropy(loss_alpha: float, alpha: float, target_entropy: float) -> float | None:
    """The policy's entropy estimate at the update's batch, -mean_b log π(ã|s) (the packed
    learner's `entropy` column), from the two values SB3's SAC.train logs for one gradient step:
    its α loss is -log α · (mean_b log π(ã|s) + H̄) with H̄ = target_entropy (-d_a), so
    -mean_b log π = loss_alpha / log α + H̄. None where |log α| < ENTROPY_MIN_LOG_ALPHA: α is
    logged in float32, and near α = 1 the ratio would amplify its rounding (past 1e-3 the
    estimate is within ~1e-3 nats; tests/test_sb3_learner.py measures it). Per update for
    gradient_steps=1 (experiment §7's); SB3 logs the mean over a train call's steps, so with more
    steps it is the ratio of two means, an approximation."""
    if not (math.isfinite(alpha) and alpha > 0 and math.isfinite(loss_alpha)):
        return None  # the NaN stop judges α and its loss themselves
    log_alpha = math.log(alpha)
    if abs(log_alpha) < ENTROPY_MIN_LOG_ALPHA:
        return None
    return loss_alpha / log_alpha + target_entropy


def is_sb3(cfg: DictConfig) -> bool:
    """Whether cfg trains with this learner (algo=sb3_sac)."""
    return str(cfg.algo.get("name", "sac")) == NAME


def require_sb3():
    """stable_baselines3, or a one-line ConfigError saying what to install."""
    try:
        import gymnasium  # noqa: F401
        import stable_baselines3
    except ModuleNotFoundError as err:
        raise ConfigError(f"algo=sb3_sac needs stable-baselines3 and gymnasium ({err.name} is not installed): "
                          'pip install "muscoord[sb3]"') from None
    return stable_baselines3


def check(cfg: DictConfig, seeds: list[int] | None) -> None:
    """One seed (cfg.seed: `seeds` None), one env: SB3's SAC trains one seed per process."""
    if seeds is not None or cfg.get("seeds", None) is not None:
        raise ConfigError("algo=sb3_sac trains one seed per process (stable-baselines3's SAC); packs are for "
                          "algo=sac: drop seeds=[...] and give seed=N")
    if int(cfg.num_envs) != 1:
        raise ConfigError(f"algo=sb3_sac trains one env (SB3's SAC, train_freq=1); got num_envs={cfg.num_envs}: use num_envs=1")
    require_sb3()


class MirroredReplayBuffer(_ReplayBuffer):
    """SB3's `ReplayBuffer` whose `add` also stores the left-right mirror of each transition
    (experiment §7: legs swapped in observation, next observation and action; reward unchanged).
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


def load_model(state: dict, device="cpu", env=None):
    """SB3's SAC from a checkpoint's `sb3_model` bytes."""
    return require_sb3().SAC.load(io.BytesIO(state["sb3_model"]), env=env, device=str(device))


def rng_state() -> dict:
    """torch (CPU), numpy and python RNG states, and every CUDA device's when CUDA is present."""
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict, log: logging.Logger = log) -> None:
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


def _model_bytes(model) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)  # SB3's zip: parameters, optimizers, entropy coefficient, counters
    return buffer.getvalue()


def train(folders: list[RunFolder], device, cleanup, stop: StopSignals, on_accept=None) -> dict[int, dict]:
    """Train the one claimed folder with SB3's SAC to its end (or a stop); {seed: results}."""
    (folder,) = folders
    cfg, run_dir = folder.cfg, folder.run_dir
    algo = cfg.algo
    if algo.get("num_threads"):  # else runners.train's cores / parallel jobs
        torch.set_num_threads(int(algo.num_threads))
    seed = int(cfg.seed)
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    if cfg.deterministic:
        torch.use_deterministic_algorithms(True)
    gym_env = MuscoordEnv.from_config(cfg)  # seeded by SB3 (seed=cfg.seed) at its first reset
    legged = gym_env.legged
    eval_env = build_env(cfg, num_envs=int(cfg.eval.episodes), seed=seed, device=device)
    total, warmup = int(cfg.total_frames), int(algo.warmup_frames)
    capacity = replay_capacity(total, 1, 1, mirrored=legged.is_biped, buffer_size=int(algo.buffer_size))
    buffer_class, buffer_kwargs = None, {}
    if legged.is_biped:
        obs_perm, action_perm = mirror_indices(cfg.task, gym_env.torchrl_env.transform[0].kind, str(cfg.obs.name))
        buffer_class, buffer_kwargs = MirroredReplayBuffer, {"obs_perm": obs_perm, "action_perm": action_perm}
    venv = DummyVecEnv([lambda: gym_env])
    model = require_sb3().SAC(
        "MlpPolicy", venv, learning_rate=float(algo.lr), buffer_size=capacity, learning_starts=warmup,
        batch_size=int(algo.batch_size), tau=float(algo.tau), gamma=float(algo.gamma),
        train_freq=int(algo.train_freq), gradient_steps=int(algo.gradient_steps), ent_coef=algo.ent_coef,
        replay_buffer_class=buffer_class, replay_buffer_kwargs=buffer_kwargs,
        policy_kwargs={"net_arch": [int(h) for h in algo.hidden]}, seed=seed, device=str(device), verbose=0)
    folder.write_config()  # once every part was built: bad values leave no folder behind
    if on_accept is not None:
        on_accept()

    required = RESUME_KEYS + (("replay",) if cfg.checkpoint.replay_buffer else ())
    try:
        loaded = load_checkpoint(run_dir / CHECKPOINT, required, map_location="cpu")
    except CheckpointError as err:
        folder.log.error("%s", err)
        raise TrainingError(str(err)) from None
    resumed = None
    if loaded is not None:
        state, used = loaded
        if state.get("algo") != NAME:
            raise ConfigError(f"{used} is not a checkpoint of algo=sb3_sac; use another hydra.run.dir")
        model = load_model(state, device, env=venv)
        if "replay" in state:
            model.replay_buffer = grown(pickle.loads(state["replay"]), capacity)
        model._last_obs = None  # saved in SB3's zip: learn() would step on without a reset
        venv._reset_seeds()  # SAC.load seeded it again (seed=cfg.seed): its reset would restart at episode 0
        set_rng_state(state["rng"], folder.log)
        gym_env.reset(seed=seed)  # the run's episode stream, then on from its episode count
        legged._episode[:] = state["train_episodes"]
        resumed = (int(state["frames"]), float(state["wall_time_s"]), used.name)
    record_precision(folder, "fp32", PRECISION_REASON, device, frames=0 if resumed is None else resumed[0])
    model.set_logger(Logger(folder=None, output_formats=[]))  # its values are read, not printed
    bound = upper_bound(legged.control_hz, float(cfg.task.episode_seconds), float(cfg.task.target_velocity))
    record = RunRecord.open(folder, list(legged.term_names), bound, resumed, cleanup, loss_mean=numpy_mean)
    periodic_seed, final_seed = eval_seeds(seed, int(cfg.eval.seed_offset))[:2]
    identity_of_run = {**identity(cfg), "algo": NAME, "body_mass_kg": round(float(legged.body.model.body_mass.sum()), 4),
                       "precision": "fp32", "precision_reason": PRECISION_REASON}
    run = _Steps(record, model, gym_env, eval_env, periodic_seed, stop, final_seed, identity_of_run)
    if record.frames < total:
        model.learn(total - record.frames, callback=run.callback(), log_interval=None,
                    reset_num_timesteps=record.frames == 0)
    run.bar.close()
    if record.state != TRAINING:  # a non-finite loss
        return {folder.seed: record.results}
    if stop.requested:
        message = record.stopped(stop.name)
        folder.log.warning("%s", message)
        raise RunStopped(message, stop.signum)
    # --- final evaluation on fresh terrain: the same terrains as a packed run of this seed; its sampled
    # actions draw from a generator of the run's seed (forked), so an evaluation at a budget leaves SB3's alone
    return {folder.seed: record.finish(sb3_policy(model), eval_env, final_seed, identity_of_run, label=" (sb3_sac)",
                                       rng_seed=seed)}


def grown(buffer, capacity: int):
    """SB3's replay buffer with room for `capacity` transitions (a run extended to a larger
    total_frames), its rows oldest first; the buffer itself when it has room already."""
    if buffer.buffer_size >= capacity:
        return buffer
    size = buffer.buffer_size if buffer.full else buffer.pos
    for name in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
        old = getattr(buffer, name, None)
        if old is None:
            continue
        rows = np.concatenate([old[buffer.pos:], old[:buffer.pos]]) if buffer.full else old[:size]
        new = np.zeros((capacity, *old.shape[1:]), dtype=old.dtype)
        new[:size] = rows
        setattr(buffer, name, new)
    buffer.buffer_size, buffer.pos, buffer.full = capacity, size, False
    return buffer


class _Steps:
    """SB3's step boundaries fed into the run's record: episode sums, losses, the cadence."""

    def __init__(self, record: RunRecord, model, gym_env, eval_env, periodic_seed: int, stop: StopSignals,
                 final_seed: int, identity: dict):
        self.record, self.model, self.gym_env, self.eval_env = record, model, gym_env, eval_env
        self.periodic_seed, self.stop, self.final_seed, self.identity = periodic_seed, stop, final_seed, identity
        self.terms = list(gym_env.legged.term_names)
        self.episode = {"return": 0.0, **{t: 0.0 for t in self.terms}}
        self.updates = model._n_updates
        self.stopping = False
        self.bar = progress_bar(record.cfg, int(record.cfg.total_frames), str(record.cfg.run_name),
                                initial=record.frames)

    def callback(self):
        steps = self

        class Callback(BaseCallback):
            def _on_step(self) -> bool:  # after each env step, before its transition is stored
                steps.record_step(self.locals["rewards"][0], self.locals["dones"][0], self.locals["infos"][0])
                return not steps.stopping

            def _on_rollout_start(self) -> None:  # the last step stored and its update done
                steps.boundary(int(self.model.num_timesteps))

            def _on_training_end(self) -> None:
                steps.boundary(int(self.model.num_timesteps))

        return Callback()

    def record_step(self, reward, done, info) -> None:
        ep = self.episode
        ep["return"] += float(reward)
        for t in self.terms:
            ep[t] += info["reward_terms"][t]
        if done:
            self.record.interval.add_episode(ep["return"], bool(info["unstable"]), {t: ep[t] for t in self.terms})
            self.episode = {"return": 0.0, **{t: 0.0 for t in self.terms}}

    def boundary(self, frames: int) -> None:
        """After frame `frames` was stored and its update (past the warm-up) taken."""
        record = self.record
        if self.stopping or frames <= record.frames:  # stopping: the step that ended learn() is not kept
            return
        record.frames = frames
        if self.model._n_updates > self.updates:
            self.updates = self.model._n_updates
            values = self.model.logger.name_to_value
            losses = {column: float(values[key]) for key, column in LOSS_KEYS.items() if key in values}
            if "loss_alpha" in losses and "alpha" in losses:  # ent_coef=auto
                entropy = sb3_entropy(losses["loss_alpha"], losses["alpha"], float(self.model.target_entropy))
                if entropy is not None:
                    losses["entropy"] = entropy
            if not record.record_losses(losses):
                self.stopping = True  # the next step's callback ends learn()
                return
        due = record.after_frame(self.stop.requested, periodic_evaluation=self._periodic_evaluation,
                                 save_checkpoint=self.checkpoint,
                                 budget_evaluation=lambda: record.evaluate_budget(
                                     sb3_policy(self.model), self.eval_env, self.final_seed, self.identity,
                                     label=" (sb3_sac)", rng_seed=int(record.cfg.seed)))
        if due.row:
            self.bar.update(frames - self.bar.n)
        if self.stop.requested:
            self.stopping = True  # the next step's callback ends learn()

    def _periodic_evaluation(self) -> dict:
        self.eval_env.set_seed(self.periodic_seed)  # the same evaluation terrains every time
        with torch_threads(eval_threads(self.record.cfg)):
            return evaluate(sb3_policy(self.model), self.eval_env, int(self.record.cfg.eval.episodes))

    def checkpoint(self) -> None:
        record, cfg = self.record, self.record.cfg
        state = {
            "algo": NAME,
            "frames": record.frames,
            "wall_time_s": time.perf_counter() - record.start,
            "sb3_model": _model_bytes(self.model),
            "rng": rng_state(),
            "train_episodes": self.gym_env.legged._episode.copy(),
            "config": OmegaConf.to_container(cfg, resolve=True),
        }
        if cfg.checkpoint.replay_buffer:
            state["replay"] = pickle.dumps(self.model.replay_buffer, protocol=pickle.HIGHEST_PROTOCOL)
        record.folder.write_or_stop(
            lambda: save_checkpoint(state, record.run_dir / CHECKPOINT, keep_previous=record.latest_readable),
            f"checkpoint at frame {record.frames} not written: ")
        record.saved()
