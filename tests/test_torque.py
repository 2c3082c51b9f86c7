"""Acceptance 2: the torque MuJoCo applied equals -K(θ-θ_eq) - Dθ̇ of experiment §3, per substep."""

import numpy as np
import pytest
import torch

from muscoord import make_env
from tests.conftest import SPEC_C_KD, spec_decode, spec_stiffness_matrix


def spec_damping_matrix(task, k_mono, k_bi):
    """D: the structure of K with every pair's d = sqrt(c_kd k)."""
    return spec_stiffness_matrix(task, np.sqrt(SPEC_C_KD * np.asarray(k_mono)),
                                 np.sqrt(SPEC_C_KD * np.asarray(k_bi)))


@pytest.mark.parametrize("task", ["monoped", "biped"])
@pytest.mark.parametrize("controller,kind,fixed_k", [("mc", "mc", None), ("mo", "mo", None),
                                                     ("fi600", "fi", 600.0)])
def test_joint_torque_matches_impedance_law(task, controller, kind, fixed_k, torch_seed):
    env = make_env(task, controller, "nominal", freq=20, num_envs=2, seed=3, record_substeps=True)
    td = env.reset()
    d_a = env.action_spec.shape[-1]
    worst = 0.0
    for _ in range(6):
        action = torch.rand(2, d_a, generator=torch_seed) * 2 - 1
        td["action"] = action
        prev_state = td["state"].clone()
        td = env.step(td)
        sub = td["next", "substeps"]
        n_j = sub["joint_angle"].shape[-1]
        for i in range(2):
            theta_eq, k_mono, k_bi = spec_decode(task, kind, action[i].numpy(), fixed_k or 0.0)
            K = spec_stiffness_matrix(task, k_mono, k_bi)
            D = spec_damping_matrix(task, k_mono, k_bi)
            theta = sub["joint_angle"][i].double().numpy()        # [N, n_j]
            theta_dot = sub["joint_velocity"][i].double().numpy()
            applied = sub["joint_torque"][i].double().numpy()
            expected = -(theta - theta_eq) @ K.T - theta_dot @ D.T
            err = np.linalg.norm(applied - expected, axis=-1) / np.linalg.norm(expected, axis=-1)
            worst = max(worst, err.max())
            # each substep's torque sits with the state it came from: substep 0 is s_t
            np.testing.assert_allclose(theta[0], prev_state[i, 2 : 2 + n_j].double(), atol=1e-6)
        td = td["next"]
    assert worst < 1e-4, f"relative torque error {worst:.2e}"
    # the law is not trivially satisfied by zero torques
    assert td["substeps", "joint_torque"].abs().max() > 1.0


def test_biarticular_pair_couples_joints():
    """MC with only the hip-knee pair stiff: the hip feels the knee's displacement."""
    env = make_env("monoped", "mc", "nominal", freq=20, num_envs=1, seed=0, record_substeps=True)
    td = env.reset()
    # θ_eq: hip 0, knee -90°, ankle 0; all monoarticular k = 0; k12 = 1500; k23 = 0
    a_theta = [2 * (0 + np.pi / 3) / np.pi - 1, 2 * (-np.pi / 2 + 17 * np.pi / 18) / (17 * np.pi / 18) - 1, 0.0]
    td["action"] = torch.tensor([a_theta + [-1, -1, -1, 1, -1]], dtype=torch.float32)
    sub = env.step(td)["next", "substeps"]
    theta = sub["joint_angle"][0, 0].double().numpy()
    tau = sub["joint_torque"][0, 0].double().numpy()
    stretch = (theta[0] - 0.0) + (theta[1] + np.pi / 2)
    assert abs(tau[0]) > 100 and tau[0] == pytest.approx(tau[1], rel=1e-5)
    assert tau[0] == pytest.approx(-1500 * stretch - np.sqrt(0.02 * 1500) * sub["joint_velocity"][0, 0, :2].double().sum().item(), rel=1e-4)
    assert abs(tau[2]) < 1e-9  # the knee-ankle pair is slack
