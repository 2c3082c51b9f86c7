"""Acceptance 1: check_env_specs for every body x controller x condition x frequency."""

import pytest
import torch
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.envs.utils import check_env_specs

from muscoord import make_env
from muscoord.make import ComposedEnv
from tests.conftest import BIPED_CONDITIONS, MONOPED_CONDITIONS, SPEC_ACTION_DIM

CELLS = [("monoped", c, o) for c in ("mc", "mo", "fi300") for o in MONOPED_CONDITIONS] + [
    ("biped", c, o) for c in ("mc", "mo", "fi300") for o in BIPED_CONDITIONS
]


def spec_obs_dim(task, obs, d_a):
    """experiment §5 table."""
    if task == "biped":
        return {"nominal": 13, "substituted": 8}[obs]
    return {"nominal": 11, "delayed": 11 + d_a, "partial": 7, "delayed_partial": 7 + d_a,
            "substituted": 7}[obs]


@pytest.mark.parametrize("num_envs", [1, 4])
@pytest.mark.parametrize("freq", [20, 10, 5, 3])
@pytest.mark.parametrize("task,controller,obs", CELLS)
def test_check_env_specs(task, controller, obs, freq, num_envs):
    env = make_env(task, controller, obs, freq=freq, num_envs=num_envs, seed=1)
    check_env_specs(env, seed=1)
    d_a = SPEC_ACTION_DIM[(task, controller[:2])]
    assert env.action_spec.shape == (num_envs, d_a)
    assert env.observation_spec["observation"].shape == (num_envs, spec_obs_dim(task, obs, d_a))
    assert env.base_env.n_step == 600 // freq
    assert env.base_env.max_steps == 20 * freq


@pytest.mark.parametrize("task", ["monoped", "biped"])
def test_record_substeps_specs(task):
    env = make_env(task, "mc", "nominal", freq=10, num_envs=2, record_substeps=True)
    check_env_specs(env, seed=0)
    n_j = 3 if task == "monoped" else 4
    td = env.rand_step(env.reset())
    for key in ("joint_angle", "joint_velocity", "joint_torque"):
        assert td["next", "substeps", key].shape == (2, 60, n_j)
    names = {"monoped": {"healthy", "forward", "ctrl", "knee"},
             "biped": {"healthy", "forward", "ctrl_left", "ctrl_right", "cross", "ground"}}[task]
    assert set(td["next", "reward_terms"].keys()) == names


def _random_policy(action_dim, seed):
    g = torch.Generator().manual_seed(seed)

    def policy(td):
        return td.set("action", torch.rand(*td.batch_size, action_dim, generator=g) * 2 - 1)

    return policy


@pytest.mark.parametrize("task,obs", [("monoped", "delayed"), ("monoped", "substituted"), ("biped", "nominal")])
def test_direct_step_equals_torchrl_step(task, obs):
    """ComposedEnv.step's direct path gives exactly what TorchRL's TransformedEnv.step gives,
    over episodes with falls and partial resets, with training's RewardSum appended."""
    fast = make_env(task, "mc", obs, freq=20, num_envs=3, seed=4)
    other = make_env(task, "mc", obs, freq=20, num_envs=3, seed=4)
    reference = TransformedEnv(other.base_env, other.transform.clone())
    assert type(fast) is ComposedEnv and type(reference) is TransformedEnv
    for env in (fast, reference):
        env.append_transform(RewardSum(in_keys=["reward"], out_keys=["episode_reward"]))
    d_a = fast.action_spec.shape[-1]
    runs = [
        env.rollout(120, _random_policy(d_a, seed=9), break_when_any_done=False)
        for env in (fast, reference)
    ]
    assert runs[0]["next", "done"].any(), "no episode ended: resets untested"
    assert set(runs[0].keys(True, True)) == set(runs[1].keys(True, True))
    for key in runs[1].keys(True, True):
        torch.testing.assert_close(runs[0][key], runs[1][key], rtol=0, atol=0, msg=str(key))


def test_output_keys_and_the_command_the_base_env_got():
    """README: the output holds `state` (s_t) but no `command`; the controller's decode gives it."""
    env = make_env("monoped", "mc", "nominal", freq=20, num_envs=2, seed=0)
    got = []
    step = env.base_env._step
    env.base_env._step = lambda td: got.append(td["command"].clone()) or step(td)
    out = env.rollout(3, _random_policy(8, seed=1))
    keys = set(out.keys(True, True))
    assert "command" not in keys and ("next", "command") not in keys
    assert "state" in keys and ("next", "state") in keys
    theta_eq, k = env.transform[0].decode(out["action"])
    torch.testing.assert_close(torch.cat([theta_eq, k], -1), torch.stack(got, 1), rtol=1e-6, atol=1e-5)
