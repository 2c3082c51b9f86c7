"""Acceptance 3 (rewards): every term recomputed from the substep trace per SPEC §6."""

import math

import mujoco
import numpy as np
import torch

from muscoord import make_env


def spec_forward(v, vd=1.0):
    return np.where(v <= vd, v, 2 * vd - v)


def spec_healthy(z, pitch):
    return ((-math.pi / 12 < pitch) & (pitch < math.pi / 6) & (0.9 < z) & (z < 2.1)).astype(float)


def test_monoped_reward_terms():
    env = make_env("monoped", "mc", "nominal", freq=10, num_envs=3, seed=2, record_substeps=True)
    base = env.base_env
    td = env.reset()
    torch.manual_seed(0)
    knee_fractions = []
    for step in range(12):
        a = torch.rand(3, 8) * 2 - 1
        a[:, 1] = 1.0 if step % 2 else 0.9  # knee θ_eq near 0: hyperextension happens
        td["action"] = a
        x0 = base._qpos[:, 0].copy()
        td = env.step(td)
        nxt = td["next"]
        terms = {k: nxt["reward_terms", k].squeeze(-1).double().numpy() for k in ("healthy", "forward", "ctrl", "knee")}
        sub = nxt["substeps"]
        tau = sub["joint_torque"].double().numpy()
        knee = sub["joint_angle"][..., 1].double().numpy()
        v = (base._qpos[:, 0] - x0) / 0.1
        s = nxt["state"].double().numpy()
        np.testing.assert_allclose(nxt["forward_velocity"].squeeze(-1).double(), v, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(terms["forward"], spec_forward(v), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(terms["ctrl"], -2e-6 * (tau**2).sum(-1).mean(-1), rtol=1e-5)
        np.testing.assert_allclose(terms["knee"], -0.1 * (knee > 0).mean(-1), atol=1e-7)
        np.testing.assert_array_equal(terms["healthy"], spec_healthy(s[:, 0], s[:, 1]))
        np.testing.assert_array_equal(nxt["terminated"].squeeze(-1).numpy(), terms["healthy"] == 0)
        total = sum(terms.values())
        np.testing.assert_allclose(nxt["reward"].squeeze(-1).double(), total, rtol=1e-5, atol=1e-6)
        knee_fractions.extend((knee > 0).mean(-1))
        td = nxt
    assert any(0 < f < 1 for f in knee_fractions), "the knee term was never exercised"


def tip_order(model, qpos):
    """sign(x_left_tip - x_right_tip), from MuJoCo kinematics of a fresh MjData."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    left = data.site("tip_left").xpos[0]
    right = data.site("tip_right").xpos[0]
    return np.sign(left - right)


def test_biped_reward_terms():
    env = make_env("biped", "mo", "nominal", freq=10, num_envs=2, seed=4, record_substeps=True)
    base = env.base_env
    td = env.reset()
    reference = np.array([tip_order(base.models[i], base._qpos[i]) for i in range(2)])
    swaps = airborne_seen = 0
    for step in range(16):
        a = torch.zeros(2, 8)
        swing = 1.0 if step % 2 else -1.0  # scissor the hips to make the feet cross
        a[:, 0], a[:, 2] = swing, -swing
        a[:, 4:] = 0.5
        td["action"] = a
        td = env.step(td)
        nxt = td["next"]
        sub = nxt["substeps"]
        tau = sub["joint_torque"].double().numpy()
        contact = sub["ground_contact"].numpy()
        terms = {k: nxt["reward_terms", k].squeeze(-1).double().numpy() for k in base.term_names}
        np.testing.assert_allclose(terms["ctrl_left"], -2e-6 * (tau[..., :2] ** 2).sum(-1).mean(-1), rtol=1e-5)
        np.testing.assert_allclose(terms["ctrl_right"], -2e-6 * (tau[..., 2:] ** 2).sum(-1).mean(-1), rtol=1e-5)
        np.testing.assert_allclose(terms["ground"], -0.5 * (~contact.any(-1)).mean(-1), atol=1e-7)
        order = np.array([tip_order(base.models[i], base._qpos[i]) for i in range(2)])
        crossed = (order != 0) & (reference != 0) & (order != reference)
        reference = np.where(order != 0, order, reference)
        np.testing.assert_allclose(terms["cross"], 0.02 * 10 * crossed, atol=1e-7)
        s = nxt["state"].double().numpy()
        np.testing.assert_array_equal(terms["healthy"], spec_healthy(s[:, 0], s[:, 1]))
        swaps += crossed.sum()
        airborne_seen += (~contact.any(-1)).any()
        td = nxt
    assert swaps > 0, "the crossing term was never exercised"


def test_truncation_after_twenty_seconds_standing():
    env = make_env("monoped", "mc", "nominal", freq=20, num_envs=1, seed=0)
    base = env.base_env
    lo, hi = base.theta_eq_range[:, 0], base.theta_eq_range[:, 1]
    stand = np.concatenate([2 * (0 - lo) / (hi - lo) - 1, np.full(5, 2 * 1000 / 1500 - 1)])
    action = torch.tensor(stand, dtype=torch.float32)[None]
    td = env.reset()
    for step in range(1, 401):
        td["action"] = action
        nxt = env.step(td)["next"]
        if step < 400:
            assert not nxt["done"].any(), f"ended at step {step}"
        td = nxt
    assert nxt["truncated"].all() and not nxt["terminated"].any()
    assert nxt["reward_terms", "healthy"].item() == 1.0
