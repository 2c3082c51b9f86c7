"""Observation conditions as TorchRL transforms: what the policy sees (docs/experiment.md §5).

The base env emits the full state s_t. A condition composes
- TorchRL's `LastAction` (the previous normalized action a_{t-1}, zeros at reset),
- `PreviousState` (s_{t-1}; the initial state at reset),
- `ObservationView`, which concatenates slices of those into `observation`.

| condition       | observation                                   | monoped | biped |
|-----------------|-----------------------------------------------|---------|-------|
| nominal         | s_t                                           | 11      | 13    |
| delayed         | [s_{t-1}, a_{t-1}]                            | 11+d_a  | -     |
| partial         | [z, φ_b, θ, ẋ, ż] of s_t                     | 7       | -     |
| delayed_partial | [partial s_{t-1}, a_{t-1}]                    | 7+d_a   | -     |
| substituted     | [z, φ_b, θ_eq part of a_{t-1}, ẋ, ż]         | 7       | 8     |

State layout (n joints): [z, φ_b, θ_1..n, ẋ, ż, φ̇_b, θ̇_1..n].
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs.transforms import LastAction, Transform

from muscoord.config import check_choice

CONDITIONS = ("nominal", "delayed", "partial", "delayed_partial", "substituted")


class PreviousState(Transform):
    """Writes s_{t-1} under `prev_state` [*B, n_state]: at reset, the initial state."""

    def __init__(self, in_key: str = "state", out_key: str = "prev_state"):
        super().__init__(in_keys=[in_key], out_keys=[out_key])

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.out_keys[0], tensordict.get(self.in_keys[0]).clone())
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        tensordict_reset.set(self.out_keys[0], tensordict_reset.get(self.in_keys[0]).clone())
        return tensordict_reset

    def transform_observation_spec(self, observation_spec):
        observation_spec[self.out_keys[0]] = observation_spec[self.in_keys[0]].clone()
        return observation_spec


class ObservationView(Transform):
    """Concatenates slices of tensors into `observation` [*B, dim].

    parts: (key, index) pairs; index is a list of positions along the last
    dimension, or None for the whole tensor. A view of one whole tensor (nominal) is
    that tensor itself, not a copy, as `RenameTransform(create_copy=True)` gives it.
    """

    def __init__(self, parts, out_key: str = "observation"):
        keys = list(dict.fromkeys(key for key, _ in parts))
        super().__init__(in_keys=keys, out_keys=[out_key])
        self.parts = [(key, None if idx is None else list(idx)) for key, idx in parts]
        self._whole = self.parts[0][0] if len(self.parts) == 1 and self.parts[0][1] is None else None

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self._whole is not None:  # the view is one whole tensor: the same tensor, as RenameTransform(create_copy=True)
            next_tensordict.set(self.out_keys[0], next_tensordict.get(self._whole))
            return next_tensordict
        values = [next_tensordict.get(key) for key, _ in self.parts]
        if all(v.is_cpu and not v.requires_grad for v in values):
            # the hot path, in numpy: torch's dispatch per op costs more than the copy
            pieces = [v.numpy() if idx is None else v.numpy()[..., idx] for v, (_, idx) in zip(values, self.parts)]
            observation = torch.from_numpy(np.concatenate(pieces, axis=-1))
        else:
            pieces = [v if idx is None else v[..., idx] for v, (_, idx) in zip(values, self.parts)]
            observation = torch.cat(pieces, dim=-1)
        next_tensordict.set(self.out_keys[0], observation)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        dim = 0
        for key, idx in self.parts:
            spec = observation_spec[key]
            dim += spec.shape[-1] if idx is None else len(idx)
        ref = observation_spec[self.parts[0][0]]
        observation_spec[self.out_keys[0]] = Unbounded(
            (*ref.shape[:-1], dim), dtype=torch.float32, device=ref.device
        )
        return observation_spec


def state_indices(n_joints: int) -> dict[str, list[int]]:
    """Positions in s of: pose ([z, φ_b]), angles, trans_vel ([ẋ, ż]), all velocities."""
    n = n_joints
    return {
        "pose": [0, 1],
        "angles": list(range(2, 2 + n)),
        "trans_vel": [2 + n, 3 + n],
        "partial": list(range(0, 2 + n)) + [2 + n, 3 + n],
    }


def make_condition(name: str, *, n_joints: int, allowed=CONDITIONS) -> list[Transform]:
    """The transforms of observation condition `name`, to append after the controller."""
    check_choice("observation condition", name, list(allowed))
    idx = state_indices(n_joints)
    if name == "nominal":
        return [ObservationView([("state", None)])]
    if name == "partial":
        return [ObservationView([("state", idx["partial"])])]
    if name == "substituted":
        view = [("state", idx["pose"]), ("last_action", list(range(n_joints))), ("state", idx["trans_vel"])]
        return [LastAction(in_keys=["action"]), ObservationView(view)]
    previous = None if name == "delayed" else idx["partial"]
    view = [("prev_state", previous), ("last_action", None)]
    return [LastAction(in_keys=["action"]), PreviousState(), ObservationView(view)]
