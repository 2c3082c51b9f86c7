"""Acceptance 3 (observations): each condition shows exactly what experiment §5 says."""

import torch
from torchrl.envs.utils import step_mdp

from muscoord import make_env

N_STEPS = 6


def run(obs, task="monoped", controller="mc", seed=5, num_envs=2):
    env = make_env(task, controller, obs, freq=10, num_envs=num_envs, seed=seed)
    torch.manual_seed(0)
    return env, env.rollout(N_STEPS, break_when_any_done=False)


def test_nominal_is_the_state():
    _, r = run("nominal")
    assert torch.equal(r["observation"], r["state"])
    assert torch.equal(r["next", "observation"], r["next", "state"])


def test_delayed_is_previous_state_and_previous_action():
    _, r = run("delayed")
    # at reset: the initial state and a zero action
    assert torch.equal(r["observation"][:, 0], torch.cat([r["state"][:, 0], torch.zeros(2, 8)], -1))
    # after each step t: [s_t, a_t], i.e. the state one control period old and the last action
    expected = torch.cat([r["state"], r["action"]], -1)
    assert torch.equal(r["next", "observation"], expected)
    assert not torch.equal(r["next", "observation"][..., :11], r["next", "state"])


def test_partial_drops_exactly_the_angular_velocities():
    _, nominal = run("nominal")
    _, partial = run("partial")
    keep = [0, 1, 2, 3, 4, 5, 6]  # z, φ_b, θ1..3, ẋ, ż; dropped: φ̇_b, θ̇1..3
    assert torch.equal(partial["next", "observation"], nominal["next", "state"][..., keep])


def test_delayed_partial():
    _, r = run("delayed_partial")
    expected = torch.cat([r["state"][..., :7], r["action"]], -1)
    assert torch.equal(r["next", "observation"], expected)


def test_substituted_carries_previous_theta_eq_command():
    for task, n_j in (("monoped", 3), ("biped", 4)):
        _, r = run("substituted", task=task)
        s = r["next", "state"]
        expected = torch.cat([s[..., :2], r["action"][..., :n_j], s[..., 2 + n_j : 4 + n_j]], -1)
        assert torch.equal(r["next", "observation"], expected)
        assert torch.equal(r["observation"][:, 0, 2 : 2 + n_j], torch.zeros(2, n_j))


def test_condition_never_changes_the_physics():
    """Same seed and actions: identical terrain, start and trajectory in every condition."""
    torch.manual_seed(1)
    actions = torch.rand(N_STEPS, 2, 8) * 2 - 1
    states = {}
    for obs in ("nominal", "delayed", "partial", "delayed_partial", "substituted"):
        env = make_env("monoped", "mc", obs, freq=10, num_envs=2, seed=11)
        td = env.reset()
        trace = [td["state"]]
        for a in actions:
            td["action"] = a
            td = step_mdp(env.step(td))
            trace.append(td["state"])
        states[obs] = torch.stack(trace)
        assert env.base_env.models[1].hfield_data.std() > 0
    ref = states.pop("nominal")
    for obs, s in states.items():
        assert torch.equal(s, ref), obs
    other = make_env("monoped", "mc", "nominal", freq=10, num_envs=2, seed=12)
    assert not torch.equal(other.reset()["state"], ref[0])


def test_partial_reset_keeps_the_other_envs_memory():
    env = make_env("monoped", "mo", "delayed", freq=10, num_envs=2, seed=0)
    td = env.reset()
    td["action"] = torch.full((2, 6), 0.5)
    root = step_mdp(env.step(td))
    root["_reset"] = torch.tensor([[True], [False]])
    out = env.reset(root.clone())
    assert torch.equal(out["last_action"][1], torch.full((6,), 0.5))
    assert torch.equal(out["prev_state"][1], root["prev_state"][1])
    assert torch.equal(out["observation"][1], root["observation"][1])
    assert torch.equal(out["last_action"][0], torch.zeros(6))
    assert torch.equal(out["prev_state"][0], out["state"][0])
    assert not torch.equal(out["state"][0], root["state"][0])


def test_view_is_the_same_on_the_numpy_and_the_torch_path():
    """CPU tensors go through numpy; others (here: requiring grad) through torch.cat."""
    from tensordict import TensorDict

    from muscoord.observations import ObservationView

    torch.manual_seed(0)
    td = TensorDict({"state": torch.randn(3, 11), "last_action": torch.randn(3, 8)}, [3])
    view = ObservationView([("state", [0, 1]), ("last_action", [0, 1, 2]), ("state", [5, 6])])
    fast = view._call(td.clone())["observation"]
    graph = view._call(td.apply(lambda t: t.clone().requires_grad_()))["observation"]
    expected = torch.cat([td["state"][:, :2], td["last_action"][:, :3], td["state"][:, 5:7]], -1)
    assert torch.equal(fast, expected) and torch.equal(graph.detach(), expected) and graph.requires_grad
    whole = ObservationView([("state", None)])._call(td.clone())
    assert whole["observation"] is whole["state"]  # nominal: the state itself, no copy
