"""Running episode sums of the reward terms, a TorchRL transform (the training loop's episode rows)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform


class EpisodeTermSums(Transform):
    """Running episode sums of every reward term: `episode_terms/NAME` [*B, 1].

    The companion of TorchRL's RewardSum (which only sums reward-spec entries; the terms
    are observations of the base env). Zero at reset.
    """

    def __init__(self, terms):
        self.terms = list(terms)
        super().__init__(in_keys=[("reward_terms", t) for t in self.terms],
                         out_keys=[("episode_terms", t) for t in self.terms])

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            previous = tensordict.get(out_key, None)
            value = next_tensordict.get(in_key)
            next_tensordict.set(out_key, value if previous is None else previous + value)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            tensordict_reset.set(out_key, torch.zeros_like(tensordict_reset.get(in_key)))
        return tensordict_reset

    def transform_observation_spec(self, observation_spec):
        observation_spec["episode_terms"] = observation_spec["reward_terms"].clone()
        return observation_spec
