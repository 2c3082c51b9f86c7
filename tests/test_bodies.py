"""experiment §2: the bodies' models and the terrain."""

import mujoco
import numpy as np
import pytest

from muscoord import make_env
from muscoord.bodies import compile_model
from muscoord.config import load_group


@pytest.mark.parametrize("task,joints", [("monoped", ["hip", "knee", "ankle"]),
                                         ("biped", ["hip_left", "knee_left", "hip_right", "knee_right"])])
def test_model_has_only_muscle_forces(task, joints):
    body = compile_model(load_group("task", task))
    m = body.model
    assert m.opt.timestep == pytest.approx(1 / 600)
    assert not m.jnt_limited.any()
    assert not m.dof_armature.any() and not m.dof_damping.any() and not m.dof_frictionloss.any()
    assert not m.jnt_stiffness.any()
    assert not m.actuator_ctrllimited.any() and not m.actuator_forcelimited.any()
    names = [m.joint(i).name for i in range(m.njnt)]
    assert names == ["rootx", "rootz", "rooty"] + joints
    for j in joints:  # Hopper's axes
        np.testing.assert_allclose(m.joint(j).axis, [0, -1, 0])
    np.testing.assert_allclose(m.joint("rooty").axis, [0, 1, 0])
    # human scale: Hopper's shapes at 4500 kg/m^3 (monoped 4.5 x 15.8 kg)
    expected = {"monoped": 71.19, "biped": 78.05}[task]
    assert m.body_mass.sum() == pytest.approx(expected, abs=0.01)


def test_monoped_geometry_is_hoppers():
    m = compile_model(load_group("task", "monoped")).model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    z = {n: d.geom(n).xpos[2] for n in ("torso_geom", "thigh_geom", "shank_geom", "foot_geom")}
    assert z == pytest.approx({"torso_geom": 1.25, "thigh_geom": 0.825, "shank_geom": 0.35, "foot_geom": 0.1})
    np.testing.assert_allclose(m.geom("foot_geom").size[0], 0.06)
    assert d.geom("foot_geom").xpos[0] == pytest.approx(0.065)  # from x=-0.13 to 0.26
    assert m.geom("foot_geom").friction[0] == 2.0 and m.geom("shank_geom").friction[0] == 0.9


def test_positive_hip_flexes_thigh_forward_and_pitch_leans_forward():
    m = compile_model(load_group("task", "monoped")).model
    d = mujoco.MjData(m)
    d.joint("hip").qpos = 0.3
    mujoco.mj_kinematics(m, d)
    assert d.body("shank").xpos[0] > 0  # the knee moved forward (+x)
    d.joint("hip").qpos = 0.0
    d.joint("rooty").qpos = 0.3
    mujoco.mj_kinematics(m, d)
    top = d.geom("torso_geom").xpos + d.geom("torso_geom").xmat.reshape(3, 3) @ [0, 0, 0.2]
    assert top[0] > 0  # the torso's top moved forward


def test_uneven_terrain_redrawn_each_episode_from_the_seed():
    env = make_env("monoped", "mc", "nominal", freq=20, num_envs=2, seed=9)
    base = env.base_env
    m = base.models[0]
    assert m.hfield_ncol[0] == 4251 and m.hfield_nrow[0] == 2
    spacing = 2 * m.hfield_size[0, 0] / (m.hfield_ncol[0] - 1)
    assert spacing == pytest.approx(0.02)
    env.reset()
    first = m.hfield_data.copy() * m.hfield_size[0, 2]
    assert 0 <= first.min() and first.max() <= 0.03 and first.std() > 0.008  # U(0, 0.03): std 0.0087
    assert not np.array_equal(first, base.models[1].hfield_data * m.hfield_size[0, 2])
    env.reset()
    assert not np.array_equal(first, m.hfield_data * m.hfield_size[0, 2])
    again = make_env("monoped", "mc", "nominal", freq=20, num_envs=2, seed=9)
    again.reset()
    np.testing.assert_array_equal(again.base_env.models[0].hfield_data * m.hfield_size[0, 2], first)
    # the course covers the start area and 20 s at up to 4 m/s
    x_lo = m.geom("ground").pos[0] - m.hfield_size[0, 0]
    assert x_lo <= -4.9 and x_lo + 2 * m.hfield_size[0, 0] >= 79.9


def test_flat_ground_and_initial_state():
    env = make_env("biped", "mc", "nominal", terrain="flat", num_envs=1, seed=0)
    m = env.base_env.models[0]
    assert m.geom("ground").type == mujoco.mjtGeom.mjGEOM_PLANE and m.nhfield == 0
    s = env.reset()["state"][0].double().numpy()
    assert s[0] == pytest.approx(1.25, abs=0.005)
    assert np.abs(s[1:]).max() <= 0.005 and np.abs(s[1:]).max() > 0
