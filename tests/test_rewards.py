"""Acceptance 3 (rewards): every term recomputed from the substep trace per experiment §6."""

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


SPEC_CROSS_MARGIN = 0.05  # δ of experiment §6, m


def tip_separation(model, qpos):
    """d = x_left_tip - x_right_tip (m), from MuJoCo kinematics of a fresh MjData."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data.site("tip_left").xpos[0] - data.site("tip_right").xpos[0]


def spec_order(d, last):
    """experiment §6's hysteresis: left ahead (+1) once d > δ, right ahead (-1) once d < -δ, else the last order."""
    return np.where(d > SPEC_CROSS_MARGIN, 1.0, np.where(d < -SPEC_CROSS_MARGIN, -1.0, last))


def separations(base):
    return np.array([tip_separation(base.models[i], base._qpos[i]) for i in range(base.num_envs)])


def biped_steps(env, actions, steps):
    """Step `env` for `steps` control steps with actions(step) -> [B, d_a], resetting envs that end.

    Yields (next tensordict, d [B] after the step, order before the step [B], order after [B]),
    the orders computed here from the tip positions with the rule of experiment §6 (reference at reset:
    the order of the reset state; 0, no order yet, with the legs within δ).
    """
    base = env.base_env
    td = env.reset()
    order = spec_order(separations(base), np.zeros(base.num_envs))
    for step in range(steps):
        td["action"] = actions(step)
        nxt = env.step(td)["next"]
        d = separations(base)
        new = spec_order(d, order)
        yield nxt, d, order, new
        order = new
        done = nxt["done"].reshape(-1).numpy().copy()
        if done.any():
            nxt["_reset"] = nxt["done"].clone()
            td = env.reset(nxt)
            order = np.where(done, spec_order(separations(base), np.zeros(base.num_envs)), order)
        else:
            td = nxt


def test_biped_reward_terms():
    """An open-loop alternating gait on flat ground: the hips swap between two θ_eq every
    control period (5 Hz), knees nearly straight; 2 envs, 100 steps, reset when they fall."""
    env = make_env("biped", "mo", "nominal", freq=5, num_envs=2, seed=4, terrain="flat", record_substeps=True)
    base = env.base_env

    def gait(step):
        a = torch.zeros(2, 8)
        swing = 0.2 if step % 2 else -0.2
        a[:, 0], a[:, 2] = swing, -swing    # hips: θ_eq 24° and 48°, swapped every period
        a[:, 1] = a[:, 3] = 0.9             # knees: θ_eq -8.5°
        a[:, 4:] = 0.5                      # k = 1125 Nm/rad
        return a

    flips, partly_airborne, wide = 0, 0, 0
    for nxt, d, before, after in biped_steps(env, gait, 100):
        sub = nxt["substeps"]
        tau = sub["joint_torque"].double().numpy()
        contact = sub["ground_contact"].numpy()
        terms = {k: nxt["reward_terms", k].squeeze(-1).double().numpy() for k in base.term_names}
        np.testing.assert_allclose(terms["ctrl_left"], -2e-6 * (tau[..., :2] ** 2).sum(-1).mean(-1), rtol=1e-5)
        np.testing.assert_allclose(terms["ctrl_right"], -2e-6 * (tau[..., 2:] ** 2).sum(-1).mean(-1), rtol=1e-5)
        np.testing.assert_allclose(terms["ground"], -0.5 * (~contact.any(-1)).mean(-1), atol=1e-7)
        flipped = (before != 0) & (after != before)
        np.testing.assert_allclose(terms["cross"], 0.02 * 5 * flipped, atol=1e-7)
        s = nxt["state"].double().numpy()
        np.testing.assert_array_equal(terms["healthy"], spec_healthy(s[:, 0], s[:, 1]))
        flips += flipped.sum()
        fraction = (~contact.any(-1)).mean(-1)   # substeps with both shanks off the ground
        partly_airborne += ((fraction > 0) & (fraction < 1)).sum()
        wide += (np.abs(d) > SPEC_CROSS_MARGIN).sum()
    assert flips >= 10, f"the crossing term was paid only {flips} times: the gait does not alternate"
    assert wide >= 50, "the feet were rarely more than δ apart"
    assert partly_airborne >= 10, f"the ground term was not exercised: {partly_airborne} steps partly airborne"


def test_biped_legs_commanded_alike_are_never_paid_for_crossing():
    """Both legs commanded alike (θ_eq 0, k 1000): the tips stay within a few mm of each other, so
    the sign of d flips with numerical jitter, but the hysteretic order never flips: r_cross = 0."""
    env = make_env("biped", "mo", "nominal", freq=10, num_envs=2, seed=0, record_substeps=True)
    base = env.base_env
    lo, hi = base.theta_eq_range[:, 0], base.theta_eq_range[:, 1]
    stand = np.concatenate([2 * (0 - lo) / (hi - lo) - 1, np.full(4, 2 * 1000 / 1500 - 1)])
    action = torch.tensor(stand, dtype=torch.float32).expand(2, -1).clone()
    sign_flips, paid, steps, grounded = 0, 0, 0, 0
    last_sign = np.sign(separations(base))
    for nxt, d, before, after in biped_steps(env, lambda step: action, 180):
        paid += (nxt["reward_terms", "cross"] != 0).sum().item()
        fraction = (~nxt["substeps", "ground_contact"].numpy().any(-1)).mean(-1)
        np.testing.assert_allclose(nxt["reward_terms", "ground"].squeeze(-1).double(), -0.5 * fraction, atol=1e-7)
        grounded += (fraction == 0).sum()
        assert (after == before).all() and np.abs(d).max() < SPEC_CROSS_MARGIN
        sign = np.sign(d)
        sign_flips += ((sign != last_sign) & (sign != 0) & (last_sign != 0)).sum()
        last_sign = np.where(nxt["done"].reshape(-1).numpy(), 0, sign)
        steps += 2
    assert steps == 360 and paid == 0
    assert grounded > 100, "a shank was rarely on the ground: the ground term's 0 was not exercised"
    assert sign_flips > 10, "the tips' order never jittered: the test would not see the old bug"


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
