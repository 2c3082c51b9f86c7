"""The packed SAC learner: K seeds trained in one process, read top to bottom (docs/experiment.md §7).

    train(folders, device, cleanup, stop, on_accept)     # muscoord.train calls it for algo=sac

Every algo=sac run trains here: a solo run is a pack of one. `loop` is the training loop
(one screen); its units: `step` (act, step the K envs, store), `learn` (one gradient step
per member), `after_step` (a member's metrics row, evaluation, checkpoint, end: the cadence
of muscoord.bookkeeping), `save_member` (checkpointing), `finish_member` (the end).

Member k is the run of seed s_k in its own folder (muscoord.rundir), with the files a solo
run of that seed writes. The pack builds one env of K envs (env k draws the episodes of seed
s_k's solo run), K stacked SAC learners (`PackedSAC`) and K replay buffers (`PackedReplay`),
resumes each member from its own checkpoint, then loops: the K envs step together (warm-up:
uniform random actions from each member's own generator for its first
`algo.warmup_frames` frames), every transition goes to its member's buffer (biped: mirrored
too), then one `PackedSAC.update` takes a gradient step of every member past its warm-up.
`frames_per_batch` > 1 (a speed option and a deviation from experiment §7) takes that many env
steps, then that many updates.

A member whose loss turns non-finite stops alone (its last checkpoint kept); SIGTERM, SIGINT
and SIGUSR2 checkpoint every member at the next step and raise RunStopped.

Members share no numbers: each draws from its own generators (`packed_sac.STREAMS`), and a
call whose output a member does not use (the warm-up of one member while another acts)
leaves that member's generators as they were, so a member's run does not depend on its pack.
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from dataclasses import dataclass

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import RewardSum

from muscoord.bookkeeping import TRAINING, RunRecord, progress_bar
from muscoord.checkpoint import replay_capacity, save_checkpoint
from muscoord.learners.member_state import env_state, read_checkpoint, restore_env_state
from muscoord.checks import identity
from muscoord.episode_terms import EpisodeTermSums
from muscoord.evaluation import eval_seeds, evaluate, upper_bound
from muscoord.hardware import bf16_warning, resolve_precision
from muscoord.learners.precision import PRECISION_FILE, pack_precision, record_precision
from muscoord.make import build_env
from muscoord.mirror import mirror_indices
from muscoord.packed_sac import LOSS_KEYS, PackedSAC
from muscoord.replay import PackedReplay
from muscoord.rundir import CHECKPOINT, RUN_LOG, RunFolder, working_for
from muscoord.stopping import RunStopped, StopSignals
from muscoord.threads import eval_threads, torch_threads

NAME = "sac"
log = logging.getLogger(RUN_LOG)


@dataclass
class Member(RunRecord):
    """One seed of the pack: its run record and its slot k in the pack's env, learners and buffers."""

    index: int = -1
    precision_reason: str = ""  # why its pack trains in pack.precision (its precision.json's reason)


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
    td: object = None  # the K envs' root tensordict between steps (what the next step acts on)
    precision: str = "fp32"  # of the learners' matmuls: every member's, kept from its first start (precision.json)

    def training(self) -> list[bool]:
        return [m.state == TRAINING and m.frames < int(m.cfg.total_frames) for m in self.members]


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


# ---------------------------------------------------------------------------- step and learn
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


# ---------------------------------------------------------------------------- the loop
def loop(pack: Pack, stop: StopSignals) -> None:
    """Step, store, learn; then each member's row, evaluation, checkpoint and end."""
    cfg = pack.cfg
    block = int(cfg.frames_per_batch)  # env steps, then as many updates (x utd_ratio)
    updates = max(1, int(round(float(cfg.algo.utd_ratio) * block)))
    warmup, batch_size = int(cfg.algo.warmup_frames), int(cfg.algo.batch_size)
    td = pack.td
    with _progress_bar(pack) as bar:
        while any(pack.training()):
            stepped = [False] * len(pack.members)
            for _ in range(block):
                stepping = pack.training()
                if not any(stepping):
                    break
                td = pack.td = step(pack, td, stepping)
                stepped = [a or b for a, b in zip(stepped, stepping)]
                bar.update(sum(stepping))
            for _ in range(updates):
                learners = [s and m.state == TRAINING and m.frames > warmup for s, m in zip(stepped, pack.members)]
                if not any(learners):
                    break
                for m, losses in zip(pack.members, learn(pack.sac, pack.replay, batch_size, learners)):
                    if losses is not None and not m.record_losses(losses) and not m.folder.alone:
                        log.error("seed %d stopped: %s The other members go on.", m.seed, m.reason)
            for m in pack.members:
                if stepped[m.index] and m.state == TRAINING:
                    with working_for(m.folder):
                        after_step(pack, m, stop)
            if stop.requested:
                stop_all(pack, stop)


def after_step(pack: Pack, m: Member, stop: StopSignals) -> None:
    """Member m's metrics row (with its evaluation), checkpoint, full evaluation at a budget
    (eval.at_frames, into results_at/) and, at total_frames, its end."""
    m.after_frame(stop.requested, periodic_evaluation=lambda: periodic_evaluation(pack, m),
                  save_checkpoint=lambda: save_member(pack, m),
                  budget_evaluation=lambda: m.evaluate_budget(
                      pack.sac.member_policy(m.index), pack.eval_env,
                      eval_seeds(m.seed, int(m.cfg.eval.seed_offset)).final, _identity(pack, m), rng_seed=m.seed))
    if m.frames >= int(m.cfg.total_frames):
        finish_member(pack, m)


def periodic_evaluation(pack: Pack, m: Member) -> dict:
    """Member m's deterministic policy on its periodic evaluation terrains (`eval_seeds`),
    eval.episodes of them, on `eval_threads` torch threads; the final evaluation is bookkeeping.finish_run's."""
    pack.eval_env.set_seed(eval_seeds(m.seed, int(m.cfg.eval.seed_offset)).periodic)
    with torch_threads(eval_threads(m.cfg)), torch.random.fork_rng():  # whatever it draws, from the member's seed alone
        torch.manual_seed(m.seed)
        return evaluate(pack.sac.member_policy(m.index), pack.eval_env, int(m.cfg.eval.episodes))


def save_member(pack: Pack, m: Member) -> None:
    """Member m's checkpoint.pt (atomic; the file it replaces kept as checkpoint.prev.pt)."""
    state = {
        "frames": m.frames,
        "wall_time_s": m.wall,
        "packed_sac": pack.sac.member_state(m.index),
        "train_episodes": int(pack.env.base_env._episode[m.index]),
        "env": env_state(pack, m.index),
        "config": OmegaConf.to_container(m.cfg, resolve=True),
    }
    if m.cfg.checkpoint.replay_buffer:
        state["replay"] = pack.replay.member_state(m.index)
    path = m.run_dir / CHECKPOINT
    m.folder.write_or_stop(lambda: save_checkpoint(state, path, keep_previous=m.latest_readable),
                           f"checkpoint at frame {m.frames} not written: ")
    m.saved()


def _identity(pack: Pack, m: Member) -> dict:
    return {**identity(m.cfg), "body_mass_kg": round(pack.body_mass, 4), "precision": pack.precision,
            "precision_reason": m.precision_reason}


def finish_member(pack: Pack, m: Member) -> None:
    """The final evaluation on member m's fresh terrains into episodes.csv and results.json."""
    m.finish(pack.sac.member_policy(m.index), pack.eval_env, eval_seeds(m.seed, int(m.cfg.eval.seed_offset)).final,
             _identity(pack, m), rng_seed=m.seed)


def stop_all(pack: Pack, stop: StopSignals) -> None:
    """A signal: every training member checkpoints (if not at this frame already), says so, and
    the pack raises RunStopped (not when it came as the last members finished)."""
    training = [m for m in pack.members if m.state == TRAINING]
    if not training:
        return
    for m in training:
        with working_for(m.folder):
            if m.last_ckpt_frames != m.frames:
                save_member(pack, m)
            m.log.warning("%s", m.stopped(stop.name))
    if len(pack.members) == 1:  # a solo run
        raise RunStopped(pack.members[0].stopped(stop.name), stop.signum)
    raise RunStopped(f"pack stopped by {stop.name}: seeds {[m.seed for m in training]} checkpointed at frames "
                     f"{[m.frames for m in training]}; run the same command again to resume", stop.signum)


def _progress_bar(pack: Pack):
    """One bar over the pack's frames (every member's, together)."""
    cfg = pack.cfg
    left = sum(int(m.cfg.total_frames) - m.frames for m in pack.members if m.state == TRAINING)
    name = str(cfg.run_name) if len(pack.members) == 1 else f"{cfg.run_group}-seeds" + "-".join(
        str(m.seed) for m in pack.members)
    return progress_bar(cfg, left, name)


# ---------------------------------------------------------------------------- building and resuming
def build_pack(cfg: DictConfig, seeds: list[int], device, precision: str | None = None) -> tuple:
    """(env of K envs, evaluation env, PackedSAC, PackedReplay, mirror) for these seeds; the
    learners in `precision` (None: algo.precision, auto resolved here)."""
    threads = cfg.algo.get("num_threads", None)
    if threads is not None:  # process-wide torch threads (the env steps in C)
        torch.set_num_threads(int(threads))
    if cfg.deterministic:  # deterministic torch kernels (CPU runs are repeatable without)
        torch.use_deterministic_algorithms(True)
    # the envs' substeps on as many threads as torch has (at most one per env): a run given one
    # core (algo.num_threads=1, a joblib or Slurm share) steps on that core, not on every core
    env_threads = torch.get_num_threads()
    env = build_env(cfg, num_envs=len(seeds), seed=list(seeds), device=device,
                    num_threads=min(len(seeds), env_threads))
    env.append_transform(RewardSum(in_keys=["reward"], out_keys=["episode_reward"]))
    env.append_transform(EpisodeTermSums(list(env.base_env.term_names)))
    eval_env = build_env(cfg, num_envs=int(cfg.eval.episodes), seed=int(seeds[0]), device=device,
                         num_threads=min(int(cfg.eval.episodes), env_threads))
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_dim = env.action_spec.shape[-1]
    sac = PackedSAC(cfg.algo, seeds=seeds, obs_dim=obs_dim, action_dim=action_dim,
                    gamma=float(cfg.algo.gamma), device=device,
                    precision=precision or resolve_precision(str(cfg.algo.get("precision", "fp32")), device))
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


def _open_member(pack: Pack, folder: RunFolder, index: int, loaded, cleanup, reason: str) -> Member:
    """Write config.yaml and precision.json (once each), resume from the checkpoint read, open
    metrics.csv and the logger."""
    folder.write_config()
    record_precision(folder, pack.precision, reason, pack.sac.device,
                     frames=0 if loaded is None else int(loaded[0]["frames"]))  # once: at its first start
    resumed = None
    if loaded is not None:
        state, used = loaded
        pack.sac.load_member_state(index, state["packed_sac"])
        if "replay" in state:
            pack.replay.load_member_state(index, state["replay"])
        pack.env.base_env._episode[index] = int(state["train_episodes"])
        resumed = (int(state["frames"]), float(state["wall_time_s"]), used)
    m = Member.open(folder, pack.terms, pack.bound, resumed, cleanup)
    m.index, m.precision_reason = index, reason
    return m


def train(folders: list[RunFolder], device, cleanup, stop: StopSignals, on_accept=None) -> dict[int, dict]:
    """Train these claimed folders as one pack, each to its end (or a stop); {seed: results}
    ({"error": reason} for a member a non-finite loss stopped)."""
    cfg = folders[0].cfg
    seeds = [f.seed for f in folders]
    precision, reasons, records = pack_precision(folders, device)  # a resume keeps the precision it started with
    env, eval_env, sac, replay, mirror = build_pack(cfg, seeds, device, precision)
    base = env.base_env
    pack = Pack(cfg=cfg, members=[], env=env, eval_env=eval_env, sac=sac, replay=replay, mirror=mirror,
                bound=upper_bound(base.control_hz, float(cfg.task.episode_seconds), float(cfg.task.target_velocity)),
                body_mass=float(base.body.model.body_mass.sum()), terms=list(base.term_names), precision=precision)
    checkpoints = []
    for f in folders:  # every member's checkpoint read before any member's folder is written
        with working_for(f):
            checkpoints.append(read_checkpoint(f))
    for index, (f, loaded) in enumerate(zip(folders, checkpoints)):
        with working_for(f):
            pack.members.append(_open_member(pack, f, index, loaded, cleanup, reasons[f.seed]))
    if on_accept is not None:
        on_accept()
    asked, kept = str(cfg.algo.get("precision", "fp32")), any(r is not None for r in records.values())
    # bf16 on a CPU that emulates it: asked for (algo.precision=bf16), or kept from a first start elsewhere (auto)
    warning = None if asked == "auto" and not kept else bf16_warning(precision, device, recorded=asked == "auto")
    for m, loaded in zip(pack.members, checkpoints):
        if warning is not None:
            m.log.warning("%s", warning)
        if len(pack.members) == 1:
            m.log.info("training seed %d from frame %d", m.seed, m.frames)
        else:
            m.log.info("training in a pack of seeds %s (member %d), from frame %d", seeds, m.index, m.frames)
        m.log.info("precision %s: %s%s", precision, m.precision_reason, _kept(records[m.seed], loaded, kept))
    pack.td = env.reset()
    for m, loaded in zip(pack.members, checkpoints):
        if loaded is not None and "env" in loaded[0]:  # mid-episode, exactly where it stopped
            restore_env_state(pack, m.index, loaded[0]["env"])
    for m in pack.members:
        if m.frames >= int(m.cfg.total_frames):  # stopped in its final evaluation: only that is left
            with working_for(m.folder):
                finish_member(pack, m)
    loop(pack, stop)
    return {m.seed: m.results for m in pack.members}


def _kept(record: dict | None, loaded, pack_kept: bool) -> str:
    """How the run came by its precision: kept from its first start, or first recorded now."""
    if record is not None:
        return f" (kept from the run's first start, {PRECISION_FILE})"
    if loaded is not None and not pack_kept:
        return (f" (no {PRECISION_FILE}: a run started before muscoord recorded its precision resumes with its "
                f"config's, recorded from here on)")
    return f" (recorded in {PRECISION_FILE}: a resume keeps it)"


def check(cfg: DictConfig, seeds: list[int] | None) -> None:
    """Any pack of seeds (None: the solo run of cfg.seed) trains here."""


def member_policy(algo, state: dict, device="cpu"):
    """The policy of a pack member's checkpoint (`state["packed_sac"]`, its `member_state`):
    a TorchRL actor reading "observation"."""
    member = state["packed_sac"]
    sizes = member["sizes"]
    sac = PackedSAC(algo, seeds=[member["seed"]], obs_dim=sizes["obs_dim"], action_dim=sizes["action_dim"],
                    gamma=float(algo.gamma), device=device, precision="fp32")  # the actor acts in fp32 either way
    sac.load_member_state(0, member)
    return sac.member_policy(0)
