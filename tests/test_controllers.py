"""The controllers' command against experiment §4, on both of their paths: numpy (CPU float32
actions, the env's hot path) and torch (any other action: float64, requiring grad)."""

import numpy as np
import pytest
import torch

from muscoord import make_env
from tests.conftest import SPEC_ACTION_DIM, spec_decode


@pytest.mark.parametrize("task", ["monoped", "biped"])
@pytest.mark.parametrize("kind", ["fi", "mo", "mc"])
def test_command_is_the_spec_map_on_every_path(task, kind):
    env = make_env(task, kind, "nominal", freq=20, num_envs=4)
    controller = env.transform[0]
    torch.manual_seed(1)
    action = torch.rand(4, SPEC_ACTION_DIM[(task, kind)]) * 3 - 1.5  # some outside [-1, 1]: clipped
    fast = controller._inv_apply_transform(action)
    double = controller._inv_apply_transform(action.double())
    grad = controller._inv_apply_transform(action.clone().requires_grad_())
    assert fast.dtype == torch.float32 and fast.shape == (4, env.base_env.n_joints + env.base_env.n_pairs)
    assert grad.requires_grad  # the torch path keeps the graph
    for i in range(4):
        theta_eq, k_mono, k_bi = spec_decode(task, kind, action[i].numpy(), fixed_k=300.0)
        expected = np.concatenate([theta_eq, k_mono, k_bi])  # FI, MO: the pairs at k = 0
        for command in (fast, double, grad):
            np.testing.assert_allclose(command[i].detach().numpy(), expected, rtol=1e-6, atol=1e-4)


def test_nan_action_is_refused_on_every_path():
    env = make_env("monoped", "mc", "nominal", freq=20)
    controller = env.transform[0]
    action = torch.zeros(1, 8)
    action[0, 2] = float("nan")
    for a in (action, action.double(), action.clone().requires_grad_()):
        with pytest.raises(ValueError, match="MC action holds NaN"):
            controller._inv_apply_transform(a)
