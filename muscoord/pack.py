"""Train K seeds in one process (issue 12, SPEC §7): the training loop, read top to bottom.

    run_pack(cfg, seeds=[0, 1, 2], run_dirs=[".../seed0", ".../seed1", ".../seed2"])

Every algo=sac run trains here: a solo run is a pack of one (`training.run_training`).
The loop is `_loop` (one screen); its units: `step` (act, step the envs, store), `learn`
(one gradient step per member), `_after_block` (a member's metrics row, evaluation,
checkpoint), `save_member` (checkpointing), `finish_member` (the end), `attach_member_log`
and muscoord.loggers (logging), muscoord.metrics (the metrics file).

Member k is the run of seed s_k in run_dirs[k], with the files a solo run of that seed
writes there: config.yaml (its own seed, and provenance), metrics.csv, checkpoint.pt
(+ checkpoint.prev.pt), results.json, train.log (its own lines only). The pack:

1. checks every member before touching any folder: a bad config, a folder that holds a
   different config (the keys named) refuses the whole pack; a complete member
   (results.json) is skipped, and the others train as a pack of the remaining seeds;
2. takes every member folder's lock, builds one env of K envs (env k draws the episodes
   of seed s_k's solo run), K stacked SAC learners (`PackedSAC`) and K replay buffers
   (`PackedReplay`), and resumes each member from its own checkpoint;
3. loops: the K envs step together (warm-up: uniform random actions from each member's
   own generator for its first `algo.warmup_frames` frames), every transition is stored
   in its member's buffer (biped: mirrored too), then one `PackedSAC.update` takes a
   gradient step of every member past its warm-up. `frames_per_batch` > 1 (a speed
   option and a deviation from SPEC §7) takes that many env steps, then that many updates;
4. per member: a metrics.csv row every `metrics_interval` frames, an evaluation every
   `eval.interval` frames, a checkpoint every `checkpoint.interval` frames, and at
   total_frames its final evaluation into results.json.

A frame is one control step of one member; every member counts its own. A member whose
loss turns non-finite stops alone (its last checkpoint kept, the reason in its train.log)
and the pack raises TrainingError naming it once the others are done. SIGTERM, SIGINT and
SIGUSR2 checkpoint every member at the next step and raise RunStopped.

Members share no numbers: each draws from its own generators (`packed_sac.STREAMS`), and a
call whose output a member does not use (the warm-up of one member while another acts)
leaves that member's generators as they were, so a member's run does not depend on its pack.
"""

from __future__ import annotations

import contextvars
import logging
import math
import shutil
import sys
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from torchrl.envs import RewardSum
from tqdm.auto import tqdm

from muscoord.agent import LOSS_KEYS
from muscoord.checkpoint import (CheckpointError, load_checkpoint, remove_stale_temps, replay_capacity,
                                 save_checkpoint, write_atomic)
from muscoord.config import ConfigError, check_choice
from muscoord.evaluation import eval_seeds, evaluate, upper_bound
from muscoord.loggers import close_logger, make_logger
from muscoord.make import build_env
from muscoord.metrics import MetricsFile
from muscoord.mirror import mirror_indices
from muscoord.packed_sac import PRECISIONS, PackedReplay, PackedSAC, check_seeds
from muscoord.provenance import provenance
from muscoord.runlock import LOCK, RunLock, not_writable
from muscoord.stopping import RunStopped, StopSignals
from muscoord.training import (CHECKPOINT, CONFIG, METRICS, PROGRESS_SECONDS_LOG, PROGRESS_SECONDS_TTY,
                               EpisodeTermSums, TrainingError, _check_writable, _finished_run, finish_run,
                               _write_or_stop as write_or_stop, identity, metric_columns, resolve_device, validate)

PACK_LOG = "muscoord.pack"
log = logging.getLogger(PACK_LOG)

METRICS_INTERVAL = 50  # frames per metrics.csv row when the config has no metrics_interval
# Keys a pack checkpoint must hold to go on training from it.
RESUME_KEYS = ("frames", "wall_time_s", "packed_sac", "train_episodes")


# ---------------------------------------------------------------------------- members
@dataclass
class Interval:
    """What one member saw since its last metrics row: its updates' losses, its finished episodes."""

    loss_sums: dict = field(default_factory=lambda: dict.fromkeys(LOSS_KEYS, 0.0))
    updates: int = 0
    returns: list = field(default_factory=list)
    unstable: int = 0
    terms: dict = field(default_factory=dict)  # term name -> [episode sums]

    def add_losses(self, losses: dict) -> None:
        for key, value in losses.items():
            self.loss_sums[key] += value
        self.updates += 1

    def add_episode(self, ret: float, unstable: bool, terms: dict) -> None:
        self.returns.append(ret)
        self.unstable += int(unstable)
        for t, value in terms.items():
            self.terms.setdefault(t, []).append(value)

    def row(self, bound: float) -> dict:
        """The row's loss and episode columns (metric_columns): losses averaged over the
        updates, returns and reward terms over the episodes finished in the interval."""
        row = {}
        if self.updates:
            row.update({k: v / self.updates for k, v in self.loss_sums.items()})
        if self.returns:
            mean = float(np.mean(self.returns))
            row.update(episodes=len(self.returns), unstable_episodes=self.unstable, train_return=mean,
                       train_normalized_return=mean / bound)
            row.update({f"train_{t}": float(np.mean(v)) for t, v in self.terms.items()})
        return row


TRAINING, DONE, FAILED = "training", "done", "failed"


@dataclass
class Member:
    """One seed of the pack: its config, folder, files and counters (frames: its own)."""

    index: int  # its slot k in the pack's env, learners and buffers
    seed: int
    cfg: DictConfig
    run_dir: Path
    log: logging.Logger
    fresh: bool  # the folder held nothing before this pack (removed again on a ConfigError)
    metrics: MetricsFile | None = None  # opened once the pack is built
    frames: int = 0
    checked: int = 0  # its frames when its rows, evaluations and checkpoints were last due-checked
    start: float = 0.0  # perf_counter() at its frame 0 (a resumed run's wall time carried on)
    state: str = TRAINING
    reason: str = ""
    logger: object = None  # dashboard logger (muscoord.loggers), None for logger=none
    last_ckpt_frames: int | None = None
    latest_readable: bool = False  # checkpoint.pt is a good file, kept as .prev by the next save
    interval: Interval = field(default_factory=Interval)
    results: dict | None = None
    alone: bool = False  # the only member trained: a solo run (no seed named in its errors)

    def crossed(self, every: int) -> bool:
        """Whether a multiple of `every` frames lies in (frames at its last check, frames now]."""
        return self.frames // every > self.checked // every

    @property
    def names(self) -> str:
        """What its errors start with: "seed <s>: " in a pack of several, "" alone."""
        return "" if self.alone else f"seed {self.seed}: "

    @property
    def wall(self) -> float:
        return time.perf_counter() - self.start


def member_config(cfg: DictConfig, seed: int) -> DictConfig:
    """The config of seed `seed`'s solo run: cfg with seed=seed and no seeds list."""
    out = cfg.copy()
    with open_dict(out):
        out.seed = int(seed)
        if "seeds" in out:
            out.seeds = None
    return out


def metrics_interval(cfg: DictConfig) -> int:
    value = cfg.get("metrics_interval", METRICS_INTERVAL)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"metrics_interval must be a positive integer (frames per metrics.csv row), got {value!r}")
    return value


def check_pack(cfg: DictConfig, seeds, run_dirs) -> tuple[list[int], list[Path]]:
    """The seeds and folders of a pack, or ConfigError naming what is wrong."""
    seeds = check_seeds(seeds)
    run_dirs = [Path(d) for d in run_dirs]
    if len(run_dirs) != len(seeds):
        raise ConfigError(f"{len(seeds)} seeds {seeds} but {len(run_dirs)} run folders: give one folder per seed")
    resolved = [d.resolve() for d in run_dirs]
    if len(set(resolved)) != len(resolved):
        raise ConfigError(f"run folders {[str(d) for d in run_dirs]} repeat a folder: each member needs its own")
    if int(cfg.num_envs) != 1:
        raise ConfigError(f"num_envs={cfg.num_envs}: training runs one env per seed (one update right after each "
                          f"env step, SPEC §7); to step more envs, train more seeds together: seeds=[0,1,2,3,4]")
    if cfg.algo.get("name") == "sb3_sac":
        raise ConfigError("algo=sb3_sac trains one seed per process (stable-baselines3's SAC); packs are for "
                          "algo=sac: drop seeds=[...] and give seed=N")
    metrics_interval(cfg)
    check_choice("algo.precision", str(cfg.algo.get("precision", "fp32")), PRECISIONS)
    return seeds, run_dirs


def command_line_seeds(cfg: DictConfig, override_keys) -> list[int] | None:
    """The seeds of `seeds=[...]` (runners.train), None for a solo run (seeds: null), or
    ConfigError: a bad list (empty, repeated, not integers) or seeds together with `seed=`."""
    seeds = cfg.get("seeds", None)
    if seeds is None:
        return None
    if "seed" in override_keys:
        raise ConfigError(f"seeds={_plain(seeds)} and seed={cfg.seed} given together: a pack trains the seeds of "
                          f"seeds=[...], a solo run the one of seed=N; give one of them")
    return check_seeds(_plain(seeds))


def _plain(value):
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


def pack_folders(run_dir: Path, seeds: list[int]) -> tuple[Path, list[Path]]:
    """(the pack's own folder, each member's folder) beside Hydra's run dir (.../seed<s>):
    members in the solo folders .../seed<s_k>, the pack in .../seeds<s_0>-<s_1>-...
    (Hydra's record of the launch and pack.log, every member's lines)."""
    parent = Path(run_dir).parent
    return parent / ("seeds" + "-".join(str(s) for s in seeds)), [parent / f"seed{s}" for s in seeds]


def plan(cfg: DictConfig, seeds, run_dirs) -> tuple[list[tuple[int, DictConfig, Path]], dict[int, dict]]:
    """Read-only: ([(seed, config, folder)] of the members to train, {seed: results} of the
    complete ones). Every member's config is validated and every folder checked before any
    is written: one bad config or one folder of another config refuses the whole pack."""
    seeds, run_dirs = check_pack(cfg, seeds, run_dirs)
    todo, done, refused = [], {}, []
    for seed, run_dir in zip(seeds, run_dirs):
        member_cfg = member_config(cfg, seed)
        validate(member_cfg)
        eval_seeds(seed, int(member_cfg.eval.seed_offset))  # its evaluation terrains are no one's training ones
        try:
            results = _finished_run(member_cfg, run_dir)
        except ConfigError as err:
            refused.append((seed, str(err)))
            continue
        if results is None:
            todo.append((seed, member_cfg, run_dir))
        else:
            done[seed] = results
    if refused and len(seeds) == 1:  # a solo run: its own reason
        raise ConfigError(refused[0][1])
    if refused:
        reasons = " | ".join(f"seed {seed}: {reason}" for seed, reason in refused)
        raise ConfigError(f"pack of seeds {seeds} refused, nothing was written: {reasons}")
    return todo, done


# ---------------------------------------------------------------------------- per-member logs
_WORKING_FOR = contextvars.ContextVar("muscoord_pack_member", default=None)


@contextmanager
def working_for(member: Member):
    """Lines the library logs in this block (checkpoint fallbacks, metrics repairs, lock
    takeovers) go to this member's train.log."""
    token = _WORKING_FOR.set(member.seed)
    try:
        yield
    finally:
        _WORKING_FOR.reset(token)


class _MemberLines(logging.Filter):
    """Admit member `seed`'s own logger, library lines logged while working for it, and
    process-wide ones (logged while working for no member: e.g. a signal received)."""

    def __init__(self, seed: int):
        super().__init__()
        self.seed, self.own = seed, f"{PACK_LOG}.seed{seed}"

    def filter(self, record: logging.LogRecord) -> bool:
        if record.name == self.own:
            return True
        if record.name == PACK_LOG or record.name.startswith(PACK_LOG + "."):
            return False  # the pack's own lines, or another member's
        return _WORKING_FOR.get() in (self.seed, None)


def attach_member_log(member: Member, cleanup: ExitStack) -> None:
    """<run_dir>/train.log for this member's lines only (a handler on "muscoord", filtered)."""
    muscoord = logging.getLogger("muscoord")
    muscoord.setLevel(logging.INFO)
    try:
        handler = logging.FileHandler(member.run_dir / "train.log")
    except OSError as err:
        member.log.warning("cannot write %s/train.log (%s): log lines go to the console only",
                           member.run_dir, err.strerror)
        return
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    handler.addFilter(_MemberLines(member.seed))
    muscoord.addHandler(handler)
    cleanup.callback(handler.close)
    cleanup.callback(muscoord.removeHandler, handler)


# ---------------------------------------------------------------------------- random streams
@contextmanager
def streams_kept(generators, members):
    """The generators of `members` (indices into `generators`) leave the block in the state
    they entered it: a member whose output of a call is not used draws nothing from it."""
    saved = {k: generators[k].get_state() for k in members}
    try:
        yield
    finally:
        for k, state in saved.items():
            generators[k].set_state(state)


def actions(sac: PackedSAC, obs: torch.Tensor, warming: list[bool]) -> torch.Tensor:
    """Actions [K, d_a] for observations [K, obs_dim]: uniform random for members in their
    warm-up (their "warmup" stream), the stochastic policy for the others (their "act" stream)."""
    K, obs = sac.K, obs.unsqueeze(1)
    if all(warming):
        return sac.act(obs, "random").squeeze(1)
    if not any(warming):
        return sac.act(obs, "stochastic").squeeze(1)
    with streams_kept(sac.generators["act"], [k for k in range(K) if warming[k]]):
        policy = sac.act(obs, "stochastic")
    with streams_kept(sac.generators["warmup"], [k for k in range(K) if not warming[k]]):
        uniform = sac.act(obs, "random")
    mask = torch.tensor(warming, device=policy.device).view(K, 1, 1)
    return torch.where(mask, uniform, policy).squeeze(1)


def learn(sac: PackedSAC, replay: PackedReplay, batch_size: int, learners: list[bool]) -> list[dict | None]:
    """One gradient step of the members marked in `learners` ([K] bools), each on a batch from
    its own buffer: [{loss key: float}] per member (None for the others)."""
    others = [k for k in range(sac.K) if not learners[k]]
    sac.set_active(learners)
    with streams_kept(sac.generators["update"], others), streams_kept(replay.generators, others):
        out = sac.update(replay.sample(batch_size))
    values = torch.stack([out[key].float() for key in LOSS_KEYS], 1).cpu().tolist()  # [K, n_keys]
    return [dict(zip(LOSS_KEYS, v)) if learners[k] else None for k, v in enumerate(values)]


# ---------------------------------------------------------------------------- the pack
@dataclass
class Pack:
    """What the K members share: the training env, an evaluation env, the learners, the buffers."""

    cfg: DictConfig  # the common config (member 0's)
    members: list[Member]
    env: object
    eval_env: object
    sac: PackedSAC
    replay: PackedReplay
    mirror: tuple | None  # biped: (observation permutation, action permutation)
    bound: float  # U, the return of a perfect episode
    body_mass: float
    terms: list[str]

    def training(self) -> list[bool]:
        return [m.state == TRAINING and m.frames < int(m.cfg.total_frames) for m in self.members]


def run_pack(cfg: DictConfig, seeds, run_dirs, on_accept=None) -> list[dict]:
    """Train seeds [s_0..s_K-1] of `cfg` together, member k in run_dirs[k]; return each
    seed's results dict (those of complete members as they were), in the order of `seeds`.

    Refusals (ConfigError) come before any folder is written; one raised once folders are
    made (a folder in use, a bad value found while building) removes those this call made.
    `on_accept()` runs once the pack is built and its members' config.yaml written
    (runners.train: Hydra's own files).
    """
    device = resolve_device(cfg.device)
    todo, done = plan(cfg, seeds, run_dirs)
    members: list[Member] = []
    try:
        with ExitStack() as cleanup:
            lock_members(todo, members, cleanup)
            left = [m for m in members if m.results is None]
            if left:
                _train_members(left, device, cleanup, on_accept)
    except ConfigError:
        for m in members:
            if m.fresh and not (m.run_dir / CONFIG).exists():
                shutil.rmtree(m.run_dir, ignore_errors=True)
        raise
    done.update({m.seed: m.results for m in members})
    seeds = check_seeds(seeds)
    failed = [f"seed {seed}: {done[seed]['error']}" for seed in seeds if "error" in done[seed]]
    if failed and len(seeds) == 1:
        raise TrainingError(done[seeds[0]]["error"])  # a solo run (a pack of one)
    if failed:
        raise TrainingError(f"{len(failed)} of {len(seeds)} members stopped: {' | '.join(failed)}")
    return [done[seed] for seed in seeds]


def lock_members(todo, members: list, cleanup: ExitStack) -> None:
    """Make and lock every member folder (FolderInUse names a live holder), appending each
    Member to `members`; one that the lock's last holder finished meanwhile gets its
    results and is not trained. The members to train are numbered 0.. in order."""
    for seed, member_cfg, run_dir in todo:
        fresh = not run_dir.exists() or {p.name for p in run_dir.iterdir()} <= {LOCK}
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except PermissionError as err:
            raise not_writable(run_dir, err) from None
        lock = cleanup.enter_context(RunLock(run_dir))
        member = Member(index=-1, seed=seed, cfg=member_cfg, run_dir=run_dir, fresh=fresh,
                        log=logging.getLogger(f"{PACK_LOG}.seed{seed}"))
        members.append(member)
        member.results = _finished_run(member_cfg, run_dir)
        if member.results is None:
            _check_writable(run_dir)
            attach_member_log(member, cleanup)
            with working_for(member):
                lock.log_takeover()
    training = [m for m in members if m.results is None]
    for index, member in enumerate(training):
        member.index = index
        member.alone = len(training) == 1


def _train_members(members: list[Member], device, cleanup: ExitStack, on_accept) -> None:
    """Build the pack of these members, resume each, train to the end (or a stop)."""
    cfg = members[0].cfg
    seeds = [m.seed for m in members]
    env, eval_env, sac, replay, mirror = build_pack(cfg, seeds, device)
    base = env.base_env
    pack = Pack(cfg=cfg, members=members, env=env, eval_env=eval_env, sac=sac, replay=replay, mirror=mirror,
                bound=upper_bound(base.control_hz, float(cfg.task.episode_seconds), float(cfg.task.target_velocity)),
                body_mass=float(base.body.model.body_mass.sum()), terms=list(base.term_names))
    checkpoints = []
    for m in members:  # every member's checkpoint read before any member's folder is written
        with working_for(m):
            checkpoints.append(read_checkpoint(m))
    for m, loaded in zip(members, checkpoints):
        with working_for(m):
            _open_member(pack, m, loaded, cleanup)
    if on_accept is not None:
        on_accept()
    for m in members:
        if len(members) == 1:
            m.log.info("training seed %d from frame %d", m.seed, m.frames)
        else:
            m.log.info("training in a pack of seeds %s (member %d), from frame %d", seeds, m.index, m.frames)
    for m in members:
        if m.frames >= int(m.cfg.total_frames):  # stopped in its final evaluation: only that is left
            with working_for(m):
                finish_member(pack, m)
    stop = cleanup.enter_context(StopSignals())
    try:
        _loop(pack, stop)
    except RunStopped:
        stop.call_previous()  # e.g. submitit's requeue, now that the checkpoints are written
        raise


def build_pack(cfg: DictConfig, seeds: list[int], device) -> tuple:
    """(env of K envs, evaluation env, PackedSAC, PackedReplay, mirror) for these seeds."""
    threads = cfg.algo.get("num_threads", None)
    if threads is not None:  # as agent.make_sac: process-wide torch threads (the env steps in C)
        torch.set_num_threads(int(threads))
    if cfg.deterministic:  # deterministic torch kernels (CPU runs are repeatable without)
        torch.use_deterministic_algorithms(True)
    env = build_env(cfg, num_envs=len(seeds), seed=list(seeds), device=device)
    env.append_transform(RewardSum(in_keys=["reward"], out_keys=["episode_reward"]))
    env.append_transform(EpisodeTermSums(list(env.base_env.term_names)))
    eval_env = build_env(cfg, num_envs=int(cfg.eval.episodes), seed=int(seeds[0]), device=device)
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_dim = env.action_spec.shape[-1]
    sac = PackedSAC(cfg.algo, seeds=seeds, obs_dim=obs_dim, action_dim=action_dim,
                    gamma=float(cfg.algo.gamma), device=device)
    base = env.base_env
    capacity = replay_capacity(int(cfg.total_frames), int(cfg.frames_per_batch), 1, mirrored=base.is_biped,
                               buffer_size=int(cfg.algo.buffer_size))
    fields = {"observation": (obs_dim,), "action": (action_dim,), "reward": (1,),
              "next_observation": (obs_dim,), "terminated": (1,)}
    replay = PackedReplay(capacity, seeds=seeds, fields=fields, device=device)
    mirror = None
    if base.is_biped:
        mirror = mirror_indices(cfg.task, env.transform[0].kind, str(cfg.obs.name))
    return env, eval_env, sac, replay, mirror


def read_checkpoint(m: Member) -> tuple[dict, str] | None:
    """(state, file name) of member m's newest checkpoint that holds what resuming needs
    (checkpoint.pt, else checkpoint.prev.pt, said in its log), None for a fresh run.
    Read-only. A checkpoint of the old TorchRL Collector loop is a ConfigError naming it."""
    required = RESUME_KEYS + (("replay",) if m.cfg.checkpoint.replay_buffer else ())
    try:
        loaded = load_checkpoint(m.run_dir / CHECKPOINT, required, map_location="cpu")
    except CheckpointError as err:
        old = _old_loop_frames(m.run_dir / CHECKPOINT)
        if old is not None:
            raise ConfigError(f"{m.run_dir} holds a checkpoint (frame {old}) of the old TorchRL Collector loop, "
                              f"which this version cannot go on from; move the folder away to train seed {m.seed} "
                              f"again (its saved policy still loads: runners.evaluate)") from None
        m.log.error("%s", err)
        raise TrainingError(f"{m.names}{err}") from None
    if loaded is None:
        return None
    state, used = loaded
    return state, used.name


def _old_loop_frames(path: Path) -> int | None:
    """The frame of `path` when it is a checkpoint of the old solo loop ("sac", no "packed_sac"), else None."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception:  # unreadable: not for this question
        return None
    if isinstance(state, dict) and "sac" in state and "packed_sac" not in state:
        return int(state.get("frames", 0))
    return None


def _open_member(pack: Pack, m: Member, loaded, cleanup: ExitStack) -> None:
    """Write config.yaml (once), resume from the checkpoint read, open metrics.csv and the logger."""
    config_path = m.run_dir / CONFIG
    if not config_path.exists():
        saved = {**OmegaConf.to_container(m.cfg, resolve=True), "provenance": provenance()}
        text = OmegaConf.to_yaml(OmegaConf.create(saved)).encode()
        _write_or_stop(m, lambda: write_atomic(config_path, lambda f: f.write(text)))
    m.metrics = MetricsFile(m.run_dir / METRICS, metric_columns(pack.terms))
    remove_stale_temps(m.run_dir)  # this process holds the folder's lock
    wall = 0.0
    if loaded is not None:
        state, used = loaded
        pack.sac.load_member_state(m.index, state["packed_sac"])
        if "replay" in state:
            pack.replay.load_member_state(m.index, state["replay"])
        pack.env.base_env._episode[m.index] = int(state["train_episodes"])
        m.frames, wall = int(state["frames"]), float(state["wall_time_s"])
        m.checked = m.frames
        m.last_ckpt_frames, m.latest_readable = m.frames, used == CHECKPOINT
        m.metrics.truncate_after(m.frames)
        m.log.info("resuming %s from frame %d (%s)", m.run_dir, m.frames, used)
    elif m.metrics.path.exists():
        m.metrics.truncate_after(0)
    m.start = time.perf_counter() - wall
    m.logger = make_logger(m.cfg, m.run_dir)
    cleanup.callback(close_logger, m.logger)


def _loop(pack: Pack, stop: StopSignals) -> None:
    """Step, store, learn; then each member's row, evaluation, checkpoint and end."""
    cfg = pack.cfg
    block = int(cfg.frames_per_batch)  # env steps, then as many updates (x utd_ratio)
    updates = max(1, int(round(float(cfg.algo.utd_ratio) * block)))
    warmup, batch_size = int(cfg.algo.warmup_frames), int(cfg.algo.batch_size)
    td = pack.env.reset()
    with _progress_bar(pack) as bar:
        while any(pack.training()):
            stepped = [False] * len(pack.members)
            for _ in range(block):
                stepping = pack.training()
                if not any(stepping):
                    break
                td = step(pack, td, stepping)
                stepped = [a or b for a, b in zip(stepped, stepping)]
                bar.update(sum(stepping))
            for _ in range(updates):
                learners = [s and m.state == TRAINING and m.frames > warmup for s, m in zip(stepped, pack.members)]
                if not any(learners):
                    break
                for m, losses in zip(pack.members, learn(pack.sac, pack.replay, batch_size, learners)):
                    if losses is not None:
                        _record_losses(m, losses)
            for m in pack.members:
                if stepped[m.index] and m.state == TRAINING:
                    with working_for(m):
                        _after_block(pack, m, stop)
            if stop.requested:
                _stop_all(pack, stop)


def step(pack: Pack, td, stepping: list[bool]):
    """One control step of the K envs: act, step (done envs reset), store each transition
    in its member's buffer (biped: and its mirror image), count the frames and finished
    episodes of the members `stepping`. Returns the next root tensordict."""
    warming = [m.frames < int(m.cfg.algo.warmup_frames) for m in pack.members]
    action = actions(pack.sac, td["observation"], warming)
    idle = ~torch.tensor(stepping, device=action.device)
    action[idle] = 0.0  # a stopped member's env idles (its policy may hold NaN)
    td["action"] = action
    full, td = pack.env.step_and_maybe_reset(td)
    nxt = full["next"]
    rows = {"observation": full["observation"], "action": action, "reward": nxt["reward"],
            "next_observation": nxt["observation"], "terminated": nxt["terminated"].float()}
    rows = {key: value.unsqueeze(1) for key, value in rows.items()}  # [K, 1, ...]
    if pack.mirror is not None:
        obs_perm, act_perm = (torch.as_tensor(p, device=action.device) for p in pack.mirror)
        mirrored = {**rows, "observation": rows["observation"].index_select(-1, obs_perm),
                    "next_observation": rows["next_observation"].index_select(-1, obs_perm),
                    "action": rows["action"].index_select(-1, act_perm)}
        rows = {key: torch.cat([rows[key], mirrored[key]], 1) for key in rows}  # [K, 2, ...]
    pack.replay.extend(rows)
    done = nxt["done"].squeeze(-1).cpu()
    for m in pack.members:
        if not stepping[m.index]:
            continue
        m.frames += 1
        if done[m.index]:
            k = m.index
            m.interval.add_episode(float(nxt["episode_reward"][k]), bool(nxt["unstable"][k]),
                                   {t: float(nxt["episode_terms", t][k]) for t in pack.terms})
    return td


def _record_losses(m: Member, losses: dict) -> None:
    """Add one update's losses to the member's interval; a non-finite one stops the member."""
    bad = [key for key, value in losses.items() if not math.isfinite(value)]
    if not bad:
        m.interval.add_losses(losses)
        return
    kept = f"frame {m.last_ckpt_frames}" if m.last_ckpt_frames is not None else "none"
    m.reason = (f"non-finite {', '.join(bad)} at frame {m.frames}; stopped. Last good checkpoint: {kept} "
                f"({m.run_dir / CHECKPOINT}), kept unchanged.")
    m.log.error("%s", m.reason)
    if not m.alone:
        log.error("seed %d stopped: %s The other members go on.", m.seed, m.reason)
    m.state, m.results = FAILED, {"error": m.reason}


def _after_block(pack: Pack, m: Member, stop: StopSignals) -> None:
    """Member m's evaluation, metrics row, checkpoint and (at total_frames) its final evaluation."""
    cfg, total = m.cfg, int(m.cfg.total_frames)
    evaluated = m.crossed(int(cfg.eval.interval))
    checkpoint = m.crossed(int(cfg.checkpoint.interval)) or m.frames >= total or stop.requested
    row_due = evaluated or checkpoint or m.crossed(metrics_interval(cfg))
    m.checked = m.frames
    if not row_due:
        return
    row = {"frames": m.frames, "wall_time_s": round(m.wall, 3), "fps": round(m.frames / max(m.wall, 1e-9), 2),
           **m.interval.row(pack.bound)}
    if m.interval.unstable:
        m.log.warning("%d training episode(s) ended with an unstable simulation by frame %d "
                      "(terminated, counted in metrics.csv unstable_episodes)", m.interval.unstable, m.frames)
    m.interval = Interval()
    if evaluated:
        ev = _periodic_evaluation(pack, m)
        row.update(eval_return=ev["return_mean"], eval_normalized_return=ev["normalized_return_mean"],
                   eval_return_std=ev["return_std"], eval_success_rate=ev["success_rate"],
                   eval_forward_speed=ev["forward_speed_mean"])
    _write_or_stop(m, lambda: m.metrics.append(row), path=m.metrics.path)
    if m.logger is not None:
        for key, value in row.items():
            if key != "frames":
                m.logger.log_scalar(key, value, step=m.frames)
    if checkpoint:
        save_member(pack, m)
    if m.frames >= total:
        finish_member(pack, m)


def _periodic_evaluation(pack: Pack, m: Member) -> dict:
    """Member m's deterministic policy on its periodic evaluation terrains (`eval_seeds`),
    eval.episodes of them; the final evaluation is training.finish_run's."""
    pack.eval_env.set_seed(eval_seeds(m.seed, int(m.cfg.eval.seed_offset)).periodic)
    with torch.random.fork_rng():  # whatever it draws, from the member's seed alone
        torch.manual_seed(m.seed)
        return evaluate(pack.sac.member_policy(m.index), pack.eval_env, int(m.cfg.eval.episodes))


def save_member(pack: Pack, m: Member) -> None:
    """Member m's checkpoint.pt (atomic; the file it replaces kept as checkpoint.prev.pt)."""
    state = {
        "frames": m.frames,
        "wall_time_s": m.wall,
        "packed_sac": pack.sac.member_state(m.index),
        "train_episodes": int(pack.env.base_env._episode[m.index]),
        "config": OmegaConf.to_container(m.cfg, resolve=True),
    }
    if m.cfg.checkpoint.replay_buffer:
        state["replay"] = pack.replay.member_state(m.index)
    path = m.run_dir / CHECKPOINT
    _write_or_stop(m, lambda: save_checkpoint(state, path, keep_previous=m.latest_readable),
                   f"checkpoint at frame {m.frames} not written: ")
    m.last_ckpt_frames, m.latest_readable = m.frames, True


def finish_member(pack: Pack, m: Member) -> None:
    """The final evaluation on member m's fresh terrains into episodes.csv and results.json
    (training.finish_run, as every learner's run ends)."""
    results = {**identity(m.cfg), "body_mass_kg": round(pack.body_mass, 4)}
    try:
        m.results = finish_run(m.cfg, pack.sac.member_policy(m.index), pack.eval_env,
                               eval_seeds(m.seed, int(m.cfg.eval.seed_offset)).final, results, m.run_dir,
                               start=m.start, last_ckpt_frames=m.last_ckpt_frames, logger=m.logger,
                               frames=m.frames, rng_seed=m.seed, log_to=m.log)
    except TrainingError as err:
        raise TrainingError(f"{m.names}{err}") from None
    m.state = DONE


def _stop_all(pack: Pack, stop: StopSignals) -> None:
    """A signal: every training member checkpoints (if not at this frame already), says so, and
    the pack raises RunStopped."""
    for m in pack.members:
        if m.state != TRAINING:
            continue
        with working_for(m):
            if m.last_ckpt_frames != m.frames:
                save_member(pack, m)
            m.log.warning("stopped by %s at frame %d; checkpoint %s holds frame %d; run the same command "
                          "again to resume from there", stop.name, m.frames, m.run_dir / CHECKPOINT, m.frames)
    seeds = [m.seed for m in pack.members if m.state == TRAINING]
    if len(pack.members) == 1:  # a solo run
        m = pack.members[0]
        raise RunStopped(f"stopped by {stop.name} at frame {m.frames}; checkpoint {m.run_dir / CHECKPOINT} holds "
                         f"frame {m.frames}; run the same command again to resume from there", stop.signum)
    raise RunStopped(f"pack stopped by {stop.name}: seeds {seeds} checkpointed at frames "
                     f"{[m.frames for m in pack.members if m.state == TRAINING]}; run the same command again "
                     f"to resume", stop.signum)


def _write_or_stop(m: Member, write, prefix: str = "", path: Path | None = None) -> None:
    """training._write_or_stop for a file of member m: the error in its log, its name first."""
    write_or_stop(write, prefix, path, log_to=m.log, names=m.names)


def _progress_bar(pack: Pack):
    """tqdm over the pack's frames (every member's, together), redrawn at the solo loop's pace."""
    cfg = pack.cfg
    left = sum(int(m.cfg.total_frames) - m.frames for m in pack.members if m.state == TRAINING)
    interval = PROGRESS_SECONDS_TTY if sys.stderr.isatty() else PROGRESS_SECONDS_LOG
    name = str(cfg.run_name) if len(pack.members) == 1 else f"{cfg.run_group}-seeds" + "-".join(
        str(m.seed) for m in pack.members)
    return tqdm(total=left, disable=not cfg.progress, unit="frame", desc=name, dynamic_ncols=True,
                mininterval=interval)


# ---------------------------------------------------------------------------- reading a member back
def member_policy(algo, state: dict, device="cpu"):
    """The policy of a pack member's checkpoint (`state["packed_sac"]`, its `member_state`):
    a TorchRL actor reading "observation", as `training.load_policy` returns for a solo run."""
    member = state["packed_sac"]
    sizes = member["sizes"]
    sac = PackedSAC(algo, seeds=[member["seed"]], obs_dim=sizes["obs_dim"], action_dim=sizes["action_dim"],
                    gamma=float(algo.gamma), device=device)
    sac.load_member_state(0, member)
    return sac.member_policy(0)

