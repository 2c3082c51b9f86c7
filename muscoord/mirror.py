"""Left-right mirroring of biped transitions (docs/experiment.md §7).

Swapping the legs permutes the observation's joint entries and the action's joint and
pair entries; the reward is unchanged. `mirror_indices` gives those permutations for
a task, controller and condition; `mirror_transition` applies them to a batch of
transitions (`observation`, `action`, `("next", "observation")`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase


# The transition keys of a TorchRL rollout that `mirror_transition` maps (a replay row).
REPLAY_KEYS = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
               ("next", "terminated"))


def _joint_perm(mirror_joints) -> list[int]:
    return [int(j) for j in mirror_joints]


def mirror_indices(task, controller_kind: str, obs_name: str) -> tuple[list[int], list[int]]:
    """(observation permutation, action permutation) as index lists."""
    perm = _joint_perm(task.mirror_joints)
    n = len(perm)
    bi_perm = [1, 0]  # the biarticular pairs: left, right
    action = list(perm)
    if controller_kind in ("mo", "mc"):
        action += [n + p for p in perm]
    if controller_kind == "mc":
        action += [2 * n + p for p in bi_perm]
    # state [z, φ_b, θ (n), ẋ, ż, φ̇_b, θ̇ (n)]; substituted [z, φ_b, a_θ (n), ẋ, ż]
    if obs_name == "nominal":
        obs = [0, 1] + [2 + p for p in perm] + [2 + n, 3 + n, 4 + n] + [5 + n + p for p in perm]
    elif obs_name == "substituted":
        obs = [0, 1] + [2 + p for p in perm] + [2 + n, 3 + n]
    else:
        raise ValueError(f"no mirror for observation condition {obs_name!r}; biped conditions: nominal, substituted")
    return obs, action


def mirror_transition(batch: TensorDictBase, obs_perm, action_perm) -> TensorDictBase:
    """A copy of `batch` with legs swapped in observation, next observation and action."""
    out = batch.clone(False)
    obs_idx = torch.as_tensor(obs_perm, device=batch.device)
    act_idx = torch.as_tensor(action_perm, device=batch.device)
    out.set("observation", batch.get("observation").index_select(-1, obs_idx))
    out.set(("next", "observation"), batch.get(("next", "observation")).index_select(-1, obs_idx))
    out.set("action", batch.get("action").index_select(-1, act_idx))
    return out
