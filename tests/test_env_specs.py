"""Acceptance 1: check_env_specs for every body x controller x condition x frequency."""

import pytest
from torchrl.envs.utils import check_env_specs

from muscoord import make_env
from tests.conftest import BIPED_CONDITIONS, MONOPED_CONDITIONS, SPEC_ACTION_DIM

CELLS = [("monoped", c, o) for c in ("mc", "mo", "fi300") for o in MONOPED_CONDITIONS] + [
    ("biped", c, o) for c in ("mc", "mo", "fi300") for o in BIPED_CONDITIONS
]


def spec_obs_dim(task, obs, d_a):
    """SPEC §5 table."""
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
