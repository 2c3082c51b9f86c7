"""What a packed member's checkpoint holds beyond its learner, and how it is read back.

    read_checkpoint(folder)        # (state, file name) to resume from, or None for a fresh run
    env_state(pack, k)             # env k mid-episode: MuJoCo's state, terrain, counters, its root row
    restore_env_state(pack, k, s)  # and back, so a resumed or extended run goes on exactly

`pack` is a `muscoord.learners.packed.Pack` (its `env` and `td`).
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDict

from muscoord.checkpoint import CheckpointError, load_checkpoint
from muscoord.config import ConfigError
from muscoord.rundir import CHECKPOINT, RunFolder, TrainingError

# Keys a pack checkpoint must hold to go on training from it.
RESUME_KEYS = ("frames", "wall_time_s", "packed_sac", "train_episodes")


def read_checkpoint(folder: RunFolder) -> tuple[dict, str] | None:
    """(state, file name) of a member's newest checkpoint that holds what resuming needs
    (checkpoint.pt, else checkpoint.prev.pt, said in its log), None for a fresh run.
    Read-only. A checkpoint of the old TorchRL Collector loop is a ConfigError naming it."""
    required = RESUME_KEYS + (("replay",) if folder.cfg.checkpoint.replay_buffer else ())
    try:
        loaded = load_checkpoint(folder.run_dir / CHECKPOINT, required, map_location="cpu")
    except CheckpointError as err:
        old = _old_loop_frames(folder.run_dir / CHECKPOINT)
        if old is not None:
            raise ConfigError(f"{folder.run_dir} holds a checkpoint (frame {old}) of the old TorchRL Collector loop, "
                              f"which this version cannot go on from; move the folder away to train seed "
                              f"{folder.seed} again (its saved policy still loads: runners.evaluate)") from None
        folder.log.error("%s", err)
        raise TrainingError(f"{folder.names}{err}") from None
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


def env_state(pack, k: int) -> dict:
    """What env k needs to go on exactly from here: MuJoCo's state, its episode's terrain,
    step and episode counters, the biped's foot order, and its row of the root tensordict
    (observation, the condition's previous state and last action, episode sums)."""
    base = pack.env.base_env
    return {"physics": base.batch.state[k].copy(), "hfield": base.models[k].hfield_data.copy(),
            "steps": int(base._steps[k]), "episode": int(base._episode[k]), "foot_order": float(base._foot_order[k]),
            "root": pack.td[k].clone().cpu().to_dict()}


def restore_env_state(pack, k: int, state: dict) -> None:
    """Env k (and its row of pack.td) as `env_state` saved it."""
    base = pack.env.base_env
    base.batch.state[k] = state["physics"]
    base.models[k].hfield_data[:] = state["hfield"]
    base._steps[k], base._episode[k], base._foot_order[k] = state["steps"], state["episode"], state["foot_order"]
    row = pack.td[k]
    for key, value in TensorDict(state["root"], []).items(include_nested=True, leaves_only=True):
        if key in row.keys(include_nested=True):  # what the next step reads (its action is drawn anew)
            row.set_(key, value.to(row.get(key).device))
