"""Issue 14 item 2: `algo=sb3_sac` trains stable-baselines3's SAC and leaves the run folder of a TorchRL run."""

import csv
import io
import json
import pickle
import shutil
import sys

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

pytest.importorskip("gymnasium")
sb3 = pytest.importorskip("stable_baselines3")  # the sb3 extra; CI installs it with [dev]

from muscoord import bookkeeping, policies, rundir, train  # noqa: E402
from muscoord.checkpoint import load_checkpoint  # noqa: E402
from muscoord.config import CONF_DIR, ConfigError  # noqa: E402
from muscoord.evaluation import eval_seeds, evaluate  # noqa: E402
from muscoord.make import build_env  # noqa: E402
from muscoord.learners import sb3 as sb3_glue  # noqa: E402

TINY = ["logger=none", "progress=false", "freq=20", "total_frames=300", "algo.hidden=[32,32]", "algo.batch_size=32",
        "algo.warmup_frames=100", "frames_per_batch=50", "eval.interval=100", "eval.episodes=2",
        "eval.final_episodes=3", "checkpoint.interval=100"]


def cfg_of(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides))


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def sb3_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("sb3") / "run"
    torch.set_num_threads(1)
    cfg = cfg_of("algo=sb3_sac", *TINY)
    return cfg, run, train.run_one(cfg, run)


def rows(run):
    with open(run / rundir.METRICS) as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


def test_spec_settings_and_gamma():
    cfg = cfg_of("algo=sb3_sac", "freq=5")
    a = cfg.algo
    assert (list(a.hidden), a.lr, a.batch_size, a.tau, a.train_freq, a.gradient_steps, a.warmup_frames,
            a.ent_coef) == ([256, 256], 3e-4, 256, 0.005, 1, 1, 1000, "auto")
    assert a.gamma == pytest.approx(0.9) and cfg_of("algo=sb3_sac", "freq=3").algo.gamma == pytest.approx(1 - 0.5 / 3)


def test_run_folder_as_a_torchrl_run(sb3_run):
    cfg, run, results = sb3_run
    for name in ("config.yaml", "metrics.csv", "checkpoint.pt", "results.json", "episodes.csv"):
        assert (run / name).is_file(), name
    # episodes.csv: the final evaluation per episode, deterministic then stochastic (same terrains)
    with open(run / "episodes.csv", newline="") as f:
        reader = csv.DictReader(f)
        episodes = list(reader)
    from muscoord.evaluation import EPISODE_COLUMNS, read_episodes

    assert tuple(reader.fieldnames) == EPISODE_COLUMNS
    assert [(r["policy"], int(r["episode"])) for r in episodes] == [
        (p, i) for p in ("deterministic", "stochastic") for i in range(3)]
    final = read_episodes(run / "episodes.csv")["deterministic"]
    assert float(np.mean(final["return"])) == pytest.approx(results["return_mean"])
    assert float(np.mean(final["success"])) == pytest.approx(results["success_rate"])
    columns, table = rows(run)
    terms = ["healthy", "forward", "ctrl", "knee"]
    assert columns == bookkeeping.metric_columns(terms)
    assert [int(r["frames"]) for r in table] == [50, 100, 150, 200, 250, 300]
    assert [r["eval_return"] != "" for r in table] == [False, True, False, True, False, True]
    warm, learnt = table[1], table[2]  # frames 100 (warm-up only) and 150 (50 updates)
    assert warm["loss_actor"] == "" and all(learnt[k] != "" for k in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha"))
    assert learnt["entropy"] != "" and all(r["entropy"] == "" for r in table[:2])  # derived once it learns
    assert 0 < float(learnt["entropy"]) < 8 * 2  # a tanh-Normal's estimate on 8 dims, σ about 1
    assert float(learnt["alpha"]) < 1.0  # tuned down from 1.0 by its loss
    assert sum(int(r["episodes"] or 0) for r in table) > 0
    saved = json.loads((run / "results.json").read_text())
    assert saved == results and saved["algo"] == "sb3_sac" and saved["total_frames"] == 300
    for key in ("success_rate", "normalized_return_mean", "normalized_return_std", "episodes",
                "stochastic_success_rate", "provenance", "body_mass_kg"):
        assert key in saved, key


def test_entropy_derived_from_sb3s_logged_values_is_its_log_probs_mean():
    """sb3_entropy against SB3 itself: -mean log π(ã|s) of the batch SAC.train draws (the first
    `actor.action_log_prob` of a gradient step, read by a spy) for 30 updates."""
    from muscoord.gym import MuscoordEnv

    env = MuscoordEnv(freq=20)
    model = sb3.SAC("MlpPolicy", env, learning_starts=64, batch_size=32, policy_kwargs={"net_arch": [32, 32]},
                    seed=0, verbose=0)
    model.learn(total_timesteps=70)  # fills the buffer, and the first updates take α off 1
    real, drawn = model.actor.action_log_prob, []

    def spy(obs):
        action, log_prob = real(obs)
        drawn.append(float(log_prob.detach().mean()))
        return action, log_prob

    model.actor.action_log_prob = spy
    checked = 0
    for _ in range(30):
        drawn.clear()
        model.train(gradient_steps=1, batch_size=32)
        values = model.logger.name_to_value
        derived = sb3_glue.sb3_entropy(values["train/ent_coef_loss"], values["train/ent_coef"],
                                       float(model.target_entropy))
        if derived is None:
            assert abs(np.log(values["train/ent_coef"])) < sb3_glue.ENTROPY_MIN_LOG_ALPHA
            continue
        assert derived == pytest.approx(-drawn[0], abs=1e-3), (derived, -drawn[0])
        checked += 1
    assert checked >= 25
    assert sb3_glue.sb3_entropy(-0.5, 0.0, -8.0) is None and sb3_glue.sb3_entropy(float("nan"), 0.5, -8.0) is None


def test_results_are_our_evaluation_of_the_checkpoint(sb3_run):
    """results.json is muscoord.evaluation.evaluate of the saved model on the final terrains."""
    cfg, run, results = sb3_run
    state, _ = load_checkpoint(run / "checkpoint.pt", sb3_glue.RESUME_KEYS)
    assert state["algo"] == "sb3_sac" and state["frames"] == 300
    model = sb3.SAC.load(io.BytesIO(state["sb3_model"]), device="cpu")
    assert model.num_timesteps == 300 and model.gamma == pytest.approx(0.975)
    env = build_env(cfg, num_envs=int(cfg.eval.episodes), seed=int(cfg.seed))
    env.set_seed(eval_seeds(int(cfg.seed), int(cfg.eval.seed_offset)).final)
    again = evaluate(sb3_glue.sb3_policy(model), env, int(cfg.eval.final_episodes))
    for key in ("return_mean", "normalized_return_mean", "success_rate", "forward_speed_mean", "episode_length_mean"):
        assert again[key] == results[key], key


def test_resume_from_an_earlier_checkpoint(sb3_run, tmp_path):
    cfg, run, results = sb3_run
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    (copy / "results.json").unlink()
    (copy / "checkpoint.prev.pt").replace(copy / "checkpoint.pt")  # frame 200: as if killed after it
    episodes_at_200 = int(load_checkpoint(copy / "checkpoint.pt", sb3_glue.RESUME_KEYS)[0]["train_episodes"][0])
    again = train.run_one(cfg, copy)
    state, _ = load_checkpoint(copy / "checkpoint.pt", sb3_glue.RESUME_KEYS)
    assert state["frames"] == 300
    # the episode stream goes on from the checkpoint's count (not from episode 0 of the seed again)
    assert int(state["train_episodes"][0]) > episodes_at_200
    assert "resuming" in (copy / "train.log").read_text() and "from frame 200" in (copy / "train.log").read_text()
    _, table = rows(copy)
    assert [int(r["frames"]) for r in table] == [50, 100, 150, 200, 250, 300]
    assert again["total_frames"] == 300 and again["episodes"] == 3


def test_a_torchrl_folder_and_an_sb3_folder_refuse_each_other(sb3_run, tmp_path):
    cfg, run, _ = sb3_run
    with pytest.raises(ConfigError, match="different config.*algo"):
        train.run_one(cfg_of(*TINY), run)  # the TorchRL learner in an SB3 folder
    torchrl_run = tmp_path / "torchrl"
    torchrl_run.mkdir()
    OmegaConf.save(cfg_of(*TINY), torchrl_run / "config.yaml", resolve=True)  # what a TorchRL run leaves
    with pytest.raises(ConfigError, match="different config"):
        train.run_one(cfg, torchrl_run)


def test_bad_settings_fail_at_start(tmp_path):
    with pytest.raises(ConfigError, match="num_envs=2: use num_envs=1"):
        train.run_one(cfg_of("algo=sb3_sac", *TINY, "num_envs=2"), tmp_path / "a")
    assert not (tmp_path / "a").exists()


def test_without_stable_baselines3_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    with pytest.raises(ConfigError, match=r'pip install "muscoord\[sb3\]"'):
        sb3_glue.require_sb3()


def test_biped_buffer_stores_each_transition_mirrored():
    from gymnasium import spaces

    obs_perm, action_perm = [1, 0, 2], [1, 0]
    buffer = sb3_glue.MirroredReplayBuffer(8, spaces.Box(-1, 1, (3,)), spaces.Box(-1, 1, (2,)), device="cpu",
                                              obs_perm=obs_perm, action_perm=action_perm)
    obs, nxt = np.array([[1.0, 2.0, 3.0]]), np.array([[4.0, 5.0, 6.0]])
    action, reward = np.array([[0.1, 0.2]]), np.array([0.5])
    buffer.add(obs, nxt, action, reward, np.array([False]), [{}])
    assert buffer.pos == 2
    np.testing.assert_array_equal(buffer.observations[:2, 0], [[1, 2, 3], [2, 1, 3]])
    np.testing.assert_array_equal(buffer.next_observations[:2, 0], [[4, 5, 6], [5, 4, 6]])
    np.testing.assert_allclose(buffer.actions[:2, 0], [[0.1, 0.2], [0.2, 0.1]])
    np.testing.assert_array_equal(buffer.rewards[:2, 0], [0.5, 0.5])


def test_biped_run_mirrors_into_the_replay_buffer(tmp_path):
    cfg = cfg_of("algo=sb3_sac", "task=biped", *TINY, "total_frames=150", "eval.final_episodes=1",
                 "eval.final_stochastic=false")
    train.run_one(cfg, tmp_path / "run")
    state, _ = load_checkpoint(tmp_path / "run" / "checkpoint.pt", sb3_glue.RESUME_KEYS + ("replay",))
    buffer = pickle.loads(state["replay"])
    assert isinstance(buffer, sb3_glue.MirroredReplayBuffer)
    assert buffer.buffer_size == 2 * 150 and buffer.full  # every transition twice: sized to the run
    obs_perm = buffer.obs_perm
    np.testing.assert_array_equal(buffer.observations[1:300:2, 0], buffer.observations[0:300:2, 0][:, obs_perm])


def test_analyze_reads_an_sb3_run(sb3_run, tmp_path, monkeypatch):
    from runners import analyze

    cfg, run, _ = sb3_run
    loaded_cfg, policy, frames = policies.load_policy(run)
    assert frames == 300 and sb3_glue.is_sb3(loaded_cfg)
    env = build_env(loaded_cfg, num_envs=1, seed=5)
    td = env.reset()
    model = sb3.SAC.load(io.BytesIO(load_checkpoint(run / "checkpoint.pt", ("sb3_model",))[0]["sb3_model"]))
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with set_exploration_type(ExplorationType.DETERMINISTIC):
        action = policy(td.clone())["action"]
    expected, _ = model.predict(td["observation"].numpy(), deterministic=True)
    np.testing.assert_allclose(action.numpy(), expected, atol=1e-6)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    written = analyze.main([f"run={run}", "episodes=1", f"out={tmp_path}"])
    assert {p.rsplit("/", 1)[-1] for p in written} >= {"velocity_flat.png", "impedance.png"}


def test_runners_evaluate_reads_an_sb3_run(sb3_run, tmp_path):
    from runners import evaluate as evaluate_runner

    cfg, run, results = sb3_run
    final = eval_seeds(int(cfg.seed), int(cfg.eval.seed_offset)).final
    out = evaluate_runner.main([f"run={run}", "episodes=3", f"seed={final}", f"out={tmp_path / 'e.json'}"])
    assert out["trained_frames"] == 300
    for key in ("return_mean", "success_rate", "normalized_return_mean"):  # the final evaluation again
        assert out[key] == results[key], key
