"""Issue 14 items 1 and 5: the Gymnasium envs, and rendering through the env."""

import importlib
import sys
import warnings

import numpy as np
import pytest
import torch

gymnasium = pytest.importorskip("gymnasium")  # the [gym] extra; CI installs it with [dev]

import muscoord.gym  # noqa: E402  (registers the ids)
from muscoord import make_env, rendering  # noqa: E402
from muscoord.config import ConfigError  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

CELLS = [("monoped", c, o) for c in ("mc", "mo", "fi300")
         for o in ("nominal", "delayed", "partial", "delayed_partial", "substituted")]
CELLS += [("biped", c, o) for c in ("mc", "mo", "fi300") for o in ("nominal", "substituted")]
GYM_ID = {"monoped": "muscoord/Monoped-v0", "biped": "muscoord/Biped-v0"}
# Gymnasium's checker warns about every unbounded Box; the observations are unbounded (as
# in Gymnasium's own MuJoCo envs), so those two warnings are expected, and only those.
UNBOUNDED = ("observation space minimum value is -infinity", "observation space maximum value is infinity")
no_renderer = pytest.mark.skipif(bool(rendering.renderer_problem()),
                                 reason=f"no offscreen renderer here: {rendering.renderer_problem()}")


@pytest.mark.parametrize("task,controller,obs", CELLS)
def test_check_env_every_controller_and_condition(task, controller, obs):
    env = gymnasium.make(GYM_ID[task], controller=controller, obs=obs, freq=20)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)  # rendering: test_check_env_renders
    unexpected = [str(w.message) for w in caught if not any(u in str(w.message) for u in UNBOUNDED)]
    assert not unexpected
    torchrl_env = make_env(task, controller, obs, freq=20)
    d_obs = torchrl_env.observation_spec["observation"].shape[-1]
    d_act = torchrl_env.action_spec.shape[-1]
    assert env.observation_space == gymnasium.spaces.Box(-np.inf, np.inf, (d_obs,), np.float32)
    assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, (d_act,), np.float32)


def _torchrl_episodes(env, actions):
    """(obs after reset and each step, rewards, terminated, truncated) of `actions` on a
    TorchRL env of batch [1], resetting after each end as a TorchRL loop does."""
    td = env.reset()
    obs, rewards, terminated, truncated = [td["observation"][0].numpy().copy()], [], [], []
    for a in actions:
        td["action"] = torch.as_tensor(a).reshape(1, -1)
        nxt = env.step(td)["next"]
        obs.append(nxt["observation"][0].numpy().copy())
        rewards.append(float(nxt["reward"]))
        terminated.append(bool(nxt["terminated"]))
        truncated.append(bool(nxt["truncated"]))
        if nxt["done"].any():
            td = env.reset()
            obs.append(td["observation"][0].numpy().copy())
        else:
            td = nxt
    return obs, rewards, terminated, truncated


def _gym_episodes(env, actions, seed):
    ob, _ = env.reset(seed=seed)
    obs, rewards, terminated, truncated = [ob], [], [], []
    for a in actions:
        ob, r, term, trunc, _ = env.step(a)
        obs.append(ob)
        rewards.append(r)
        terminated.append(term)
        truncated.append(trunc)
        if term or trunc:
            obs.append(env.reset()[0])
    return obs, rewards, terminated, truncated


def _standing_action(env) -> np.ndarray:
    """The normalized action of θ_eq = 0 (clipped to its range) at the highest stiffness: the body stands a while."""
    base = env.base_env
    low, high = base.theta_eq_range.T
    action = np.ones(env.action_spec.shape[-1], np.float32)
    action[: base.n_joints] = np.clip((0.0 - low) / (high - low) * 2 - 1, -1, 1)
    return action


@pytest.mark.parametrize("task,controller,obs", [("monoped", "mc", "delayed"), ("biped", "fi300", "substituted")])
def test_same_physics_as_make_env(task, controller, obs):
    """Same seed, same actions, across resets after falls and time limits: identical outputs."""
    seed, max_steps = 7, 6  # a short time limit on both, so standing episodes end truncated
    reference = make_env(task, controller, obs, freq=20, seed=seed)
    stand = _standing_action(reference)
    wild = np.random.default_rng(0).uniform(-1, 1, (30, len(stand))).astype(np.float32)  # falls
    actions = [stand] * 6 + list(wild) + [stand] * 24
    reference.base_env.max_steps = max_steps
    env = gymnasium.make(GYM_ID[task], controller=controller, obs=obs, freq=20)
    env.unwrapped.legged.max_steps = max_steps
    want = _torchrl_episodes(reference, actions)
    got = _gym_episodes(env, actions, seed)
    assert any(want[2]) and any(want[3]), "the sequence should end episodes both ways"
    assert len(got[0]) == len(want[0])
    for o_got, o_want in zip(got[0], want[0]):
        assert o_got.dtype == np.float32
        np.testing.assert_array_equal(o_got, o_want)
    assert got[1:] == want[1:]  # rewards, terminated, truncated: exactly equal
    assert all(type(r) is float for r in got[1])
    assert all(type(t) is bool for t in got[2] + got[3])


def test_reset_seed_restarts_the_seeds_episodes():
    env = gymnasium.make("muscoord/Monoped-v0", obs="nominal", freq=20)
    reference = make_env("monoped", "mc", "nominal", freq=20, seed=11)
    first, second = (reference.reset()["observation"][0].numpy() for _ in range(2))
    assert not np.array_equal(first, second)
    np.testing.assert_array_equal(env.reset(seed=11)[0], first)
    np.testing.assert_array_equal(env.reset()[0], second)  # the next episode of that seed
    np.testing.assert_array_equal(env.reset(seed=11)[0], first)
    assert not np.array_equal(env.reset(seed=12)[0], first)
    unseeded = gymnasium.make("muscoord/Monoped-v0", obs="nominal", freq=20)
    assert not np.array_equal(unseeded.reset()[0], unseeded.reset()[0])


def test_info_holds_every_reward_term():
    for task, names in (("monoped", {"healthy", "forward", "ctrl", "knee"}),
                        ("biped", {"healthy", "forward", "ctrl_left", "ctrl_right", "cross", "ground"})):
        env = gymnasium.make(GYM_ID[task], controller="mo", freq=20)
        env.reset(seed=0)
        _, reward, _, _, info = env.step(np.full(env.action_space.shape, 0.3, np.float32))
        assert set(info["reward_terms"]) == names
        assert reward == pytest.approx(sum(info["reward_terms"].values()), abs=1e-5)
        assert info["reward_terms"]["healthy"] in (0.0, 1.0)
        assert isinstance(info["forward_velocity"], float) and info["unstable"] is False


def test_gymnasium_make_the_spec_example():
    env = gymnasium.make("muscoord/Monoped-v0", controller="mc", obs="delayed", freq=5, terrain="uneven")
    assert env.unwrapped.legged.control_hz == 5 and not env.unwrapped.legged.flat
    assert env.observation_space.shape == (11 + 8,) and env.action_space.shape == (8,)
    assert env.metadata["render_fps"] == 5
    flat = gymnasium.make("muscoord.gym:muscoord/Biped-v0", terrain="flat", freq=20)  # "module:id" form
    assert flat.unwrapped.legged.flat and flat.unwrapped.legged.is_biped


@pytest.mark.filterwarnings("ignore:.*render_mode='ansi':UserWarning")  # gymnasium's own, before our error
def test_bad_arguments():
    with pytest.raises(ConfigError, match=r"unknown argument\(s\) contrller .*allowed: controller, obs, freq, "
                                          r"terrain, render_mode, width, height"):
        gymnasium.make("muscoord/Monoped-v0", contrller="mc")
    with pytest.raises(ConfigError, match="unknown controller 'xx'"):
        gymnasium.make("muscoord/Monoped-v0", controller="xx")
    with pytest.raises(ConfigError, match="not defined for the biped"):
        gymnasium.make("muscoord/Biped-v0", obs="delayed")
    with pytest.raises(ConfigError, match="render_mode 'ansi' is not supported"):
        gymnasium.make("muscoord/Monoped-v0", render_mode="ansi")
    with pytest.raises(ConfigError, match="render_mode 'human' is not supported"):
        muscoord.gym.MuscoordEnv(render_mode="human")  # gymnasium.make wraps "human" over rgb_array
    env = gymnasium.make("muscoord/Monoped-v0", freq=20).unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="dtype bool"):
        env.step(np.zeros(env.action_space.shape, bool))


def test_import_without_gymnasium_names_the_extra(monkeypatch):
    monkeypatch.delitem(sys.modules, "muscoord.gym")  # restored after the test
    monkeypatch.setitem(sys.modules, "gymnasium", None)  # makes `import gymnasium` fail
    with pytest.raises(ModuleNotFoundError, match=r'pip install "muscoord\[gym\]"'):
        importlib.import_module("muscoord.gym")


# ------------------------------------------------------------------ rendering

def test_no_renderer_is_a_one_line_error(monkeypatch):
    """Runs everywhere: with MUJOCO_GL unset the probe says what to set and install."""
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(rendering, "_problem", None)  # probe again, under the unset variable
    env = make_env("monoped", "mc", "nominal", freq=20)
    env.reset()
    with pytest.raises(rendering.RendererUnavailable) as err:
        env.base_env.render()
    message = str(err.value)
    assert "\n" not in message
    for part in ("MUJOCO_GL is not set", "MUJOCO_GL=egl", "libegl1", "MUJOCO_GL=osmesa", "libosmesa6"):
        assert part in message
    assert isinstance(err.value, ConfigError)
    with pytest.raises(rendering.RendererUnavailable, match="MUJOCO_GL=egl"):
        gymnasium.make("muscoord/Monoped-v0", render_mode="rgb_array")
    monkeypatch.setenv("MUJOCO_GL", "wgl")
    monkeypatch.setattr(rendering, "_problem", None)
    assert "MUJOCO_GL=wgl is not an offscreen backend" in rendering.renderer_problem()


@no_renderer
def test_render_frames_of_every_env():
    env = make_env("monoped", "mc", "nominal", freq=20, num_envs=2, seed=0)
    env.reset()
    frames = env.base_env.render(height=60, width=80)
    assert frames.shape == (2, 60, 80, 3) and frames.dtype == np.uint8
    assert frames.std() > 10  # a picture, not a blank
    assert not np.array_equal(frames[0], frames[1])  # each env on its own terrain and start
    again = env.base_env.render(height=60, width=80)
    np.testing.assert_array_equal(again, frames)  # the same state gives the same frame
    env.rand_step(env.reset())
    assert not np.array_equal(env.base_env.render(height=60, width=80), frames)


@no_renderer
def test_gym_render_is_the_env_render():
    env = gymnasium.make("muscoord/Biped-v0", freq=20, render_mode="rgb_array", width=96, height=64)
    env.reset(seed=3)
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame, env.unwrapped.legged.render(64, 96)[0])
    check_env(env.unwrapped)  # with the render checks


@no_renderer
def test_torchrl_video_recorder(tmp_path):
    from torchrl.record import PixelRenderTransform, VideoRecorder
    from torchrl.record.loggers import CSVLogger

    env = make_env("monoped", "fi300", "nominal", freq=20, num_envs=2, seed=0)
    env.append_transform(PixelRenderTransform(height=48, width=64))
    recorder = VideoRecorder(logger=CSVLogger("video", log_dir=str(tmp_path), video_format="pt"), tag="ep")
    env.append_transform(recorder)
    td = env.rollout(3, break_when_any_done=False)
    assert td["pixels"].shape == (2, 3, 48, 64, 3) and td["pixels"].dtype == torch.uint8
    np.testing.assert_array_equal(td["next", "pixels"][:, -1].numpy(), env.base_env.render(48, 64))
    recorder.dump()
    assert [p.name for p in (tmp_path / "video" / "videos").iterdir()] == ["ep_0.pt"]
