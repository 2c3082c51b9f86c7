"""Evaluation: the upper bound from the task, disjoint evaluation seeds, runners.evaluate's output check."""

import csv
import json
import subprocess
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from muscoord import ConfigError
from muscoord.bench.torchrl_sac import make_sac
from muscoord.config import CONF_DIR
from muscoord.evaluation import eval_seeds, evaluate, upper_bound
from muscoord.make import build_env, env_config

TINY = ["logger=none", "progress=false", "freq=20", "total_frames=300", "algo.hidden=[32,32]", "algo.batch_size=32",
        "algo.warmup_frames=100", "frames_per_batch=50", "eval.episodes=2", "eval.final_episodes=2"]


def cfg_of(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def test_upper_bound_is_one_plus_the_target_velocity_per_step():
    # experiment §6: the best step is r_hlty + r_for = 1 + ẋ_d; 20 s episodes of ν_c steps per second
    assert upper_bound(10, 20.0, 1.0) == pytest.approx(400.0)    # 40 ν_c at the default 1 m/s
    assert upper_bound(10, 20.0, 2.0) == pytest.approx(600.0)
    assert upper_bound(3, 10.0, 0.5) == pytest.approx(45.0)
    cfg = env_config("monoped", "mc", "nominal", 20)
    cfg.task.target_velocity = 2.0
    env = build_env(cfg, num_envs=2, seed=0)
    result = evaluate(lambda td: td.set("action", torch.zeros(2, 8)), env, episodes=2)
    assert result["upper_bound"] == pytest.approx(3.0 * 20 * 20)
    assert result["normalized_return_mean"] == pytest.approx(result["return_mean"] / 1200.0)


def test_training_normalizes_by_the_task_target_velocity(tmp_path):
    from muscoord import train

    cfg = cfg_of(*TINY, "task.target_velocity=2.0", "eval.final_stochastic=false", "total_frames=150",
                 "eval.episodes=1", "eval.final_episodes=1")
    results = train.run_one(cfg, tmp_path / "run")
    assert results["upper_bound"] == pytest.approx(3.0 * 20 * 20)
    with (tmp_path / "run" / "metrics.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r["train_return"]]
    assert rows, "no training episode ended"
    for r in rows:
        assert float(r["train_normalized_return"]) == pytest.approx(float(r["train_return"]) / 1200.0)


def test_evaluation_seeds_are_disjoint_across_runs_and_from_training():
    offset = 1_000_000
    used = [s for seed in range(100) for s in eval_seeds(seed, offset)]
    assert len(used) == 400 and len(set(used)) == 400
    assert not set(used) & set(range(100)) and min(used) >= offset
    seeds = eval_seeds(3, offset)
    assert (seeds.periodic, seeds.final, seeds.evaluate, seeds.analyze) == (1_000_012, 1_000_013, 1_000_014, 1_000_015)
    small = [s for seed in range(10) for s in eval_seeds(seed, 10)]
    assert len(set(small)) == 40 and min(small) >= 10     # any offset above the training seeds


@pytest.mark.parametrize("seed,offset,words", [(100, 100, ["seed 100", "eval.seed_offset = 100"]),
                                               (-1, 100, ["seed", "-1", ">= 0"]),
                                               (1, "x", ["eval.seed_offset", "'x'"])])
def test_bad_evaluation_seeds_are_named(seed, offset, words):
    with pytest.raises(ConfigError) as err:
        eval_seeds(seed, offset)
    for word in words:
        assert word in str(err.value), str(err.value)


# ---------------------------------------------------------------- runners.evaluate


@pytest.fixture
def run_folder(tmp_path):
    """A run folder as training leaves it (seed 1): config.yaml and an untrained policy's checkpoint."""
    cfg = cfg_of(*TINY, "seed=1")
    sac = make_sac(cfg.algo, obs_dim=11, action_dim=8, gamma=float(cfg.algo.gamma), device="cpu")
    folder = tmp_path / "run"
    folder.mkdir()
    torch.save({"sac": sac.state_dict(), "frames": 0}, folder / "checkpoint.pt")
    (folder / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    return folder


def _cannot_write(folder: Path) -> bool:
    try:
        (folder / "probe").write_text("")
    except OSError:
        return True
    (folder / "probe").unlink()
    return False


@pytest.fixture
def read_only(run_folder):
    """The run folder made read-only: chmod for a normal user; as root (which chmod does not stop)
    the immutable attribute (chattr +i). Skipped where neither stops a write."""
    run_folder.chmod(0o555)
    immutable = False
    if not _cannot_write(run_folder):
        immutable = subprocess.run(["chattr", "+i", str(run_folder)], capture_output=True).returncode == 0
        if not immutable or not _cannot_write(run_folder):
            run_folder.chmod(0o755)
            if immutable:
                subprocess.run(["chattr", "-i", str(run_folder)])
            pytest.skip("nothing here stops this user writing into a folder")
    yield run_folder
    if immutable:
        subprocess.run(["chattr", "-i", str(run_folder)], check=True)
    run_folder.chmod(0o755)


def refused(monkeypatch, capsys, argv):
    """runners.evaluate.main(argv) must exit 2 before evaluating; its one stderr line."""
    from runners import evaluate as runner

    ran = []
    monkeypatch.setattr(runner, "evaluate", lambda *a, **k: ran.append(1))
    with pytest.raises(SystemExit) as err:
        runner.main(argv)
    lines = capsys.readouterr().err.strip().splitlines()
    assert err.value.code == 2 and not ran and len(lines) == 1, lines
    return lines[0]


def test_evaluate_on_a_read_only_run_folder_says_so_before_running(read_only, monkeypatch, capsys):
    line = refused(monkeypatch, capsys, [f"run={read_only}", "episodes=2"])
    assert f"cannot write {read_only / 'evaluation.json'}" in line and "out=<writable file>" in line
    line = refused(monkeypatch, capsys, [f"run={read_only}", "policy=random"])
    assert f"cannot write {read_only / 'evaluation_random.json'}" in line


def test_evaluate_output_whose_folder_is_a_file_or_absent(run_folder, monkeypatch, capsys):
    """Works as any user (root included): the output's folder is a regular file, or does not exist."""
    (run_folder / "notes.txt").write_text("a file")
    out = run_folder / "notes.txt" / "ev.json"
    line = refused(monkeypatch, capsys, [f"run={run_folder}", f"out={out}"])
    assert f"cannot write {out}" in line and "out=<writable file>" in line
    line = refused(monkeypatch, capsys, [f"run={run_folder}", f"out={run_folder / 'no' / 'ev.json'}"])
    assert "cannot write" in line and "no/ev.json" in line
    line = refused(monkeypatch, capsys, [f"run={run_folder}", f"out={run_folder}"])
    assert "is a folder" in line


def test_evaluate_names_a_value_that_is_no_whole_number(run_folder, monkeypatch, capsys):
    """seed=abc used to say only "invalid literal for int() with base 10: 'abc'"."""
    assert refused(monkeypatch, capsys, [f"run={run_folder}", "seed=abc"]) == \
        "error: seed must be a whole number, got 'abc'; e.g. seed=3"
    assert refused(monkeypatch, capsys, [f"run={run_folder}", "episodes=1.5"]).startswith(
        "error: episodes must be a whole number, got '1.5'")


def test_evaluate_writes_and_uses_its_own_seed(run_folder, capsys):
    from runners.evaluate import main

    out = main([f"run={run_folder}", "episodes=2"])
    saved = json.loads((run_folder / "evaluation.json").read_text())
    assert saved["episodes"] == 2 and saved == json.loads(json.dumps(out))
    assert saved["eval_seed"] == eval_seeds(1, 1_000_000).evaluate == 1_000_006
    assert not list(run_folder.glob(".*probe*"))    # the write check left nothing behind


def test_a_baseline_policy_records_no_trained_frames_of_the_folder_it_ran_in(run_folder):
    """policy=random/stand learnt nothing: their files must not claim the run's frames."""
    from runners.evaluate import main

    checkpoint = torch.load(run_folder / "checkpoint.pt", weights_only=False)
    torch.save({**checkpoint, "frames": 1234}, run_folder / "checkpoint.pt")
    assert main([f"run={run_folder}", "episodes=1"])["trained_frames"] == 1234
    for which in ("random", "stand"):
        main([f"run={run_folder}", "episodes=1", f"policy={which}"])
        saved = json.loads((run_folder / f"evaluation_{which}.json").read_text())
        assert saved["policy"] == which and saved["trained_frames"] == 0


# ---------------------------------------------------------------- the learner's objective, a standing baseline


@pytest.mark.parametrize("controller", ["mo", "mc", "fi300"])
def test_stand_still_commands_straight_legs_at_the_largest_monoarticular_stiffness(controller):
    """Decoded by the controller: θ_eq = 0 rad on every joint; k = k_max (1500 Nm/rad) on every
    monoarticular pair (FI: its own 300), 0 on every biarticular one."""
    from muscoord.controllers import ImpedanceController
    from muscoord.policies import stand_still_policy

    env = build_env(env_config("monoped", controller, "substituted", 5), num_envs=2, seed=0)
    action = stand_still_policy(env)(env.reset())["action"]
    assert action.shape == (2, {"mo": 6, "mc": 8, "fi300": 3}[controller])
    theta, k = next(t for t in env.transform if isinstance(t, ImpedanceController)).decode(action)
    assert torch.allclose(theta, torch.zeros(2, 3), atol=1e-6)
    assert torch.allclose(k[:, :3], torch.full((2, 3), 300.0 if controller == "fi300" else 1500.0))
    assert k.shape[1] == 5 and torch.all(k[:, 3:] == 0)  # the body's two biarticular pairs, unused


def test_the_discounted_return_is_the_sum_of_gamma_powers_times_each_reward():
    """evaluate(gamma=γ): Σ_t γ^t r_t per episode, recomputed here from a second rollout of the
    same constant command on the same terrain; γ = 1 gives the plain return. On flat ground the
    straight, stiff MO monoped stands for the whole 20 s (100 control steps at 5 Hz)."""
    from muscoord.policies import stand_still_policy

    def env():
        return build_env(env_config("monoped", "mo", "substituted", 5), num_envs=2, seed=4, terrain="flat")
    one, half = (evaluate(stand_still_policy(e), e, 2, gamma=g) for e, g in ((env(), 1.0), (env(), 0.5)))
    assert one["discounted_returns"] == pytest.approx(one["returns"], rel=1e-12)
    assert one["lengths"] == [100, 100] and one["success_rate"] == 1.0
    e = env()
    policy, td, rewards = stand_still_policy(e), e.reset(), []
    for _ in range(100):
        td = e.step(policy(td))
        rewards.append(td["next", "reward"].reshape(-1).double())
        td = e.step_mdp(td)
    by_hand = sum(0.5 ** t * r for t, r in enumerate(rewards))
    assert half["discounted_returns"] == pytest.approx(by_hand.tolist(), rel=1e-9)
    assert half["discounted_return_mean"] == pytest.approx(float(by_hand.mean()))
    assert "discounted_returns" not in evaluate(policy, env(), 2)  # only when asked for
