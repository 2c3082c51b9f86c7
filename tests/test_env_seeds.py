"""Issue 12 item 1: per-env seed streams, so a pack of K envs runs what K solo envs run."""

import numpy as np
import pytest
import torch

from muscoord import ConfigError, make_env
from muscoord.bodies import terrain_heights

PACK = [4, 7, 9]


def actions(env_index, steps, d_a):
    """The same action sequence [steps, d_a] for pack env i and the solo env of its seed."""
    g = torch.Generator().manual_seed(100 + env_index)
    return torch.rand(steps, d_a, generator=g) * 2 - 1


def run(env, actions_per_env, steps):
    """Step `env` with the given per-env actions, resetting envs that end; per step the
    terrain heights, the state (after a reset: the new initial state) and the reward, per env."""
    base = env.base_env
    td = env.reset()
    states, rewards, terrains = [td["state"].clone()], [], [base.models[i].hfield_data.copy() for i in range(base.num_envs)]
    for t in range(steps):
        td["action"] = torch.stack([a[t] for a in actions_per_env])
        nxt = env.step(td)["next"]
        rewards.append(nxt["reward"].clone())
        done = nxt["done"].reshape(-1).numpy().copy()
        if done.any():
            nxt["_reset"] = nxt["done"].clone()
            td = env.reset(nxt)
            for i in np.flatnonzero(done):
                terrains.append((t, int(i), base.models[i].hfield_data.copy()))
        else:
            td = nxt
        states.append(td["state"].clone())
    return torch.stack(states), torch.stack(rewards), terrains


def test_pack_env_i_equals_the_solo_env_of_its_seed():
    steps = 60
    pack = make_env("monoped", "mc", "nominal", freq=5, num_envs=3, seed=PACK)
    d_a = pack.action_spec.shape[-1]
    acts = [actions(i, steps, d_a) for i in range(3)]
    states, rewards, terrains = run(pack, acts, steps)
    resets = [(t, i) for t, i, _ in terrains[3:]]
    assert len(resets) >= 3, "too few episodes ended: the episode counters are untested"
    for i, seed in enumerate(PACK):
        solo = make_env("monoped", "mc", "nominal", freq=5, num_envs=1, seed=seed)
        s_states, s_rewards, s_terrains = run(solo, [acts[i]], steps)
        np.testing.assert_array_equal(terrains[i], s_terrains[0])                    # first episode's terrain
        assert [t for t, j, _ in terrains[3:] if j == i] == [t for t, _, _ in s_terrains[1:]]   # same falls
        for (t, j, h), (_, _, h_solo) in zip([x for x in terrains[3:] if x[1] == i], s_terrains[1:]):
            np.testing.assert_array_equal(h, h_solo)                                  # later episodes' terrain
        torch.testing.assert_close(states[:, i], s_states[:, 0], rtol=0, atol=0)      # initial states, trajectory
        torch.testing.assert_close(rewards[:, i], s_rewards[:, 0], rtol=0, atol=0)


def test_streams_of_int_and_list_seeds():
    """An int seed: env i, episode e from default_rng([seed, i, e]); a list: default_rng([seeds[i], 0, e])."""
    def heights(env, i):
        m = env.base_env.models[i]
        return m.hfield_data[: m.hfield_ncol[0]] * m.hfield_size[0, 2]

    samples = make_env("monoped").base_env.body.terrain_samples
    env = make_env("monoped", num_envs=3, seed=5)
    env.reset()
    env.reset()   # episode 1 of every env
    for i in range(3):
        expected = terrain_heights(np.random.default_rng([5, i, 1]), samples, 0.03)
        np.testing.assert_allclose(heights(env, i), expected, rtol=1e-6, atol=1e-9)
    env.set_seed([8, 5, 6])   # a list: the episode counters restart at 0
    env.reset()
    for i, s in enumerate([8, 5, 6]):
        expected = terrain_heights(np.random.default_rng([s, 0, 0]), samples, 0.03)
        np.testing.assert_allclose(heights(env, i), expected, rtol=1e-6, atol=1e-9)
    env.set_seed(5)           # back to an int
    env.reset()
    np.testing.assert_allclose(heights(env, 2), terrain_heights(np.random.default_rng([5, 2, 0]), samples, 0.03),
                               rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("seed,words", [([1, 2], ["[1, 2]", "2 seeds for 3 envs"]),
                                        ([1, -2, 3], ["-2", ">= 0"]),
                                        ([1, 2.5, 3], ["2.5", "integer"]),
                                        (-1, ["-1", ">= 0"]),
                                        ("abc", ["'abc'", "integer"]),
                                        (True, ["True", "integer"])])
def test_bad_seeds_are_named(seed, words):
    with pytest.raises(ConfigError) as err:
        make_env("monoped", num_envs=3, seed=seed)
    for word in words:
        assert word in str(err.value), str(err.value)
