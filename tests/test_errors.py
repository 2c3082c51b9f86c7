"""Bad input gets an early error naming the value and what is allowed."""

import pytest
import torch

from muscoord import ConfigError, make_env
from muscoord.env import LeggedEnv
from muscoord.config import load_group


@pytest.mark.parametrize(
    "kwargs,words",
    [
        ({"task": "triped"}, ["triped", "biped", "monoped"]),
        ({"controller": "pid"}, ["pid", "mc", "mo", "fi300"]),
        ({"obs": "blind"}, ["blind", "nominal", "delayed_partial"]),
        ({"freq": 7}, ["7", "600", "allowed", "3, 4, 5, 6"]),
        ({"freq": 0}, ["0", "allowed"]),
        ({"freq": 2.5}, ["2.5", "allowed"]),
        ({"freq": "5"}, ["'5'", "Hz"]),
        ({"freq": True}, ["True", "Hz"]),  # a bool is an int to Python, not a frequency
        ({"task": "biped", "obs": "partial"}, ["partial", "biped", "nominal, substituted"]),
        ({"task": "biped", "obs": "delayed"}, ["delayed", "biped"]),
        ({"controller": "fi0"}, ["0", "0 < k <= 1800"]),
        ({"controller": "fi2000"}, ["2000", "0 < k <= 1800"]),
        ({"num_envs": 0}, ["num_envs", "0", ">= 1"]),
        ({"num_envs": 1.5}, ["num_envs", "1.5"]),
        ({"terrain": "hilly"}, ["hilly", "uneven", "flat"]),
    ],
)
def test_bad_config_is_named(kwargs, words):
    with pytest.raises(ConfigError) as err:
        make_env(**kwargs)
    for word in words:
        assert word in str(err.value), (word, str(err.value))


def test_fixed_stiffness_bounds_inclusive():
    assert make_env(controller="fi1800").transform[0].stiffness == 1800.0
    env = make_env(controller={"name": "fi", "stiffness": 450})
    assert env.action_spec.shape[-1] == 3


def test_action_of_wrong_shape_or_nan():
    env = make_env("monoped", "mo", "nominal", freq=20, num_envs=2)
    td = env.reset()
    td["action"] = torch.zeros(2, 8)
    with pytest.raises(ValueError, match=r"MO action of shape \(2, 8\); expected last dimension d_a = 6"):
        env.step(td)
    td["action"] = torch.zeros(2, 6)
    td["action"][1, 3] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        env.step(td)


def test_base_env_checks_its_command():
    env = LeggedEnv(load_group("task", "monoped"), control_hz=20, num_envs=1)
    td = env.reset()
    td["command"] = torch.zeros(1, 4)
    with pytest.raises(ValueError, match=r"expected \(1, 8\)"):
        env.step(td)
    td["command"] = torch.zeros(1, 8)
    td["command"][0, 5] = -1.0
    with pytest.raises(ValueError, match="stiffness must be >= 0"):
        env.step(td)


@pytest.mark.parametrize("theta_eq", [0.0, 0.1])
def test_unstable_simulation_ends_only_its_episode(theta_eq):
    # θ_eq = 0.1 rad blows up at DOF 0 on the first substep: MuJoCo's warning's
    # `lastinfo` stays 0 there, so only its `number` shows the warning.
    env = LeggedEnv(load_group("task", "monoped"), control_hz=20, num_envs=2, seed=0)
    td = env.reset()
    command = torch.zeros(2, 8)
    command[:, 3:6] = 300.0
    command[0, 3:6] = 1e12  # far beyond any sane stiffness: explicit Euler blows up
    command[0, :3] = theta_eq
    td["command"] = command
    nxt = env.step(td)["next"]
    assert nxt["unstable"][0].item() and nxt["terminated"][0].item()
    assert not nxt["unstable"][1].item() and not nxt["done"][1].item()
    assert torch.isfinite(nxt["state"]).all() and torch.isfinite(nxt["reward"]).all()
    # the batch goes on: reset the broken env and step both again
    nxt["_reset"] = torch.tensor([[True], [False]])
    td = env.reset(nxt)
    td["command"] = torch.zeros(2, 8)
    td["command"][:, 3:6] = 300.0
    nxt = env.step(td)["next"]
    assert not nxt["unstable"].any()


@pytest.mark.parametrize("dtype", [torch.int64, torch.int32, torch.float64, torch.float16])
def test_action_of_another_real_dtype_is_cast(dtype):
    """An int or float64 action acts as the same float32 action: same physics, observation, last action."""
    envs = [make_env("monoped", "mc", "delayed", freq=20, num_envs=2, seed=3) for _ in range(2)]
    tds = [env.reset() for env in envs]
    g = torch.Generator().manual_seed(0)
    for _ in range(5):
        values = torch.randint(-1, 2, (2, 8), generator=g)   # -1, 0, 1: exact in every dtype
        tds[0]["action"] = values.to(dtype)
        tds[1]["action"] = values.to(torch.float32)
        outs = [env.step(td)["next"] for env, td in zip(envs, tds)]
        assert outs[0]["last_action"].dtype == outs[0]["observation"].dtype == torch.float32
        assert set(outs[0].keys(True, True)) == set(outs[1].keys(True, True))
        for key in outs[1].keys(True, True):
            torch.testing.assert_close(outs[0][key], outs[1][key], rtol=0, atol=0, msg=str(key))
        tds = outs


@pytest.mark.parametrize("dtype", [torch.bool, torch.complex64])
def test_action_of_bool_or_complex_dtype_is_refused(dtype):
    env = make_env("monoped", "mc", "nominal", freq=20, num_envs=1)
    td = env.reset()
    td["action"] = torch.zeros(1, 8, dtype=dtype)
    with pytest.raises(ValueError, match=rf"action of dtype {dtype}; expected real numbers"):
        env.step(td)
