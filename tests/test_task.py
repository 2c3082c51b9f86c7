"""Issue 5: the body and task as validated configuration."""

import mujoco
import numpy as np
import pytest

from muscoord import ConfigError
from muscoord.bodies import compile_model
from muscoord.make import build_env, env_config

# arrays that follow from masses and inertias (mj_setConst); everything else must not move
MASS_DERIVED = {"body_mass", "body_inertia", "body_subtreemass", "body_invweight0", "dof_invweight0",
                "tendon_invweight0", "dof_M0", "actuator_acc0", "cam_poscom0", "light_poscom0"}


def arrays(model):
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        try:
            value = getattr(model, name)
        except Exception:
            continue
        if isinstance(value, np.ndarray):
            out[name] = value.copy()
    return out


@pytest.mark.parametrize("task", ["monoped", "biped"])
@pytest.mark.parametrize("k", [0.5, 2.5])
def test_mass_scale_scales_masses_and_inertias_only(task, k):
    cfg = env_config(task)
    ref = compile_model(cfg.task).model
    cfg.task.mass_scale = k
    scaled = compile_model(cfg.task).model
    assert scaled.body_mass.sum() / ref.body_mass.sum() == pytest.approx(k, rel=1e-6)
    np.testing.assert_allclose(scaled.body_mass, k * ref.body_mass, rtol=1e-6)
    np.testing.assert_allclose(scaled.body_inertia, k * ref.body_inertia, rtol=1e-6)
    a, b = arrays(ref), arrays(scaled)
    changed = {n for n in a if a[n].shape == b[n].shape and not np.array_equal(a[n], b[n])}
    assert changed <= MASS_DERIVED, changed - MASS_DERIVED
    np.testing.assert_allclose(b["cam_poscom0"], a["cam_poscom0"], atol=1e-9)  # same centre of mass


def test_segment_lengths_move_joints_and_ends():
    cfg = env_config("monoped")
    cfg.task.segments.thigh.length = 0.6
    cfg.task.segments.shank.radius = 0.05
    cfg.task.init_z = 1.45
    m = compile_model(cfg.task).model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    hip_z, knee_z, ankle_z = (d.joint(j).xanchor[2] for j in ("hip", "knee", "ankle"))
    assert d.joint("rootz").qpos[0] == pytest.approx(1.45)  # qpos z is the torso-centre height
    assert hip_z == pytest.approx(1.45 - 0.2)
    assert knee_z == pytest.approx(1.45 - 0.2 - 0.6)
    assert ankle_z == pytest.approx(knee_z - 0.5)
    assert d.geom("thigh_geom").xpos[2] == pytest.approx(hip_z - 0.3)  # capsule centre mid-segment
    assert m.geom("thigh_geom").size[1] == pytest.approx(0.3)           # half-length
    assert m.geom("shank_geom").size[0] == pytest.approx(0.05)
    biped = env_config("biped")
    biped.task.segments.shank.length = 0.4
    m = compile_model(biped.task).model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    assert d.site("tip_left").xpos[2] == pytest.approx(d.joint("knee_left").xanchor[2] - 0.4)


@pytest.mark.parametrize(
    "key,value,words",
    [
        ("density", 0, ["task.density", "> 0"]),
        ("mass_scale", -1.0, ["task.mass_scale", "> 0"]),
        ("segments.thigh.length", 0.0, ["task.segments.thigh.length", "> 0"]),
        ("segments.foot.radius", "wide", ["task.segments.foot.radius", "number"]),
        ("friction.foot", 0.0, ["task.friction.foot"]),
        ("init_noise", -0.01, ["task.init_noise", ">= 0"]),
        ("terrain.spacing", 0.0, ["task.terrain.spacing"]),
        ("terrain.max_height", -0.03, ["task.terrain.max_height"]),
        ("terrain.length", 10.0, ["terrain", "does not cover"]),
        ("target_velocity", 0.0, ["task.target_velocity"]),
        ("episode_seconds", 0.0, ["task.episode_seconds"]),
        ("healthy.z", [2.1, 0.9], ["task.healthy.z", "low < high"]),
        ("healthy.pitch_deg", [10.0, 10.0], ["task.healthy.pitch_deg", "low < high"]),
        ("theta_eq_deg.knee", [0.0, -170.0], ["task.theta_eq_deg.knee", "low < high"]),
        ("muscles.c_kd", 0.0, ["task.muscles.c_kd"]),
        ("muscles.k_max", -5.0, ["task.muscles.k_max"]),
        ("init_z", 1.0, ["task.init_z", "terrain"]),
        ("sim_hz", 600.5, ["task.sim_hz", "whole"]),
    ],
)
def test_invalid_task_values_are_named(key, value, words):
    cfg = env_config("monoped")
    node = cfg.task
    *path, last = key.split(".")
    for part in path:
        node = node[part]
    node[last] = value
    with pytest.raises(ConfigError) as err:
        build_env(cfg)
    for word in words:
        assert word in str(err.value), str(err.value)


def test_flat_is_task_configuration():
    cfg = env_config("monoped")
    cfg.task.terrain.flat = True
    env = build_env(cfg)
    assert env.base_env.models[0].geom("ground").type == mujoco.mjtGeom.mjGEOM_PLANE
    assert build_env(cfg, terrain="uneven").base_env.models[0].nhfield == 1


@pytest.mark.parametrize("value,words", [(-0.01, ["task.cross_margin", "-0.01", ">= 0"]),
                                         ("wide", ["task.cross_margin", "'wide'", "number"]),
                                         (None, ["task.cross_margin", "missing"])])
def test_invalid_cross_margin_is_named(value, words):
    cfg = env_config("biped")
    if value is None:
        del cfg.task["cross_margin"]
    else:
        cfg.task.cross_margin = value
    with pytest.raises(ConfigError) as err:
        build_env(cfg)
    for word in words:
        assert word in str(err.value), str(err.value)
    assert env_config("biped").task.cross_margin == 0.05   # the experiment §6 default, m
