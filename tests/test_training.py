"""Training (issue 3): γ, mirroring, bad config, kill-and-resume, determinism, NaN stop."""

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from muscoord import make_env
from muscoord.config import CONF_DIR, ConfigError
from muscoord import policies, train
from muscoord.mirror import REPLAY_KEYS, mirror_indices, mirror_transition
from muscoord.rundir import TrainingError

ROOT = Path(__file__).resolve().parent.parent
TINY = ["logger=none", "progress=false", "freq=20", "total_frames=300", "algo.hidden=[32,32]", "algo.batch_size=32",
        "algo.warmup_frames=100", "frames_per_batch=50", "eval.episodes=2", "eval.final_episodes=2"]


def cfg_of(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides))


@pytest.mark.parametrize("freq,gamma", [(20, 0.975), (10, 0.95), (5, 0.9), (3, 1 - 0.5 / 3)])
def test_gamma_derived_from_frequency(freq, gamma):
    assert cfg_of(f"freq={freq}").algo.gamma == pytest.approx(gamma, abs=1e-12)
    assert cfg_of(f"freq={freq}", "algo.c_nu=1.0").algo.gamma == pytest.approx(1 - 1 / freq)


def test_default_config_is_the_spec_default():
    cfg = cfg_of()
    assert (cfg.task.name, cfg.controller.tag, cfg.obs.name, cfg.freq, cfg.seed) == ("monoped", "mc", "nominal", 5, 0)
    assert cfg_of("controller=fi", "controller.stiffness=450").controller.tag == "fi450"


@pytest.mark.parametrize("obs,controller", [("nominal", "mc"), ("substituted", "mo"), ("nominal", "fi300")])
def test_mirroring_twice_is_identity(obs, controller):
    task = cfg_of("task=biped").task
    env = make_env("biped", controller, obs, freq=10, num_envs=3)
    r = env.rollout(4, break_when_any_done=False).reshape(-1).select(*REPLAY_KEYS)
    perms = mirror_indices(task, controller[:2], obs)
    once = mirror_transition(r, *perms)
    twice = mirror_transition(once, *perms)
    assert (twice == r).all()
    assert not torch.equal(once["observation"], r["observation"])
    assert torch.equal(once["next", "reward"], r["next", "reward"])


def mirror_physics(qpos_or_qvel):
    """Swap the legs in qpos/qvel: [x, z, φ, hip_l, knee_l, hip_r, knee_r]."""
    return qpos_or_qvel[..., [0, 1, 2, 5, 6, 3, 4]]


@pytest.mark.parametrize("obs,controller", [("nominal", "mc"), ("substituted", "mc")])
def test_mirrored_transition_is_a_transition_of_the_body(obs, controller):
    """Start env 1 in the mirror image of env 0 and act with the mirrored action: the
    outcome is the mirror image of env 0's (flat ground, where left and right are alike)."""
    task = cfg_of("task=biped").task
    obs_perm, act_perm = mirror_indices(task, controller, obs)
    env = make_env("biped", controller, obs, freq=10, num_envs=2, terrain="flat", seed=0)
    base = env.base_env
    td = env.reset()
    base._qpos[1] = mirror_physics(base._qpos[0])
    base._qvel[1] = mirror_physics(base._qvel[0])
    torch.manual_seed(0)
    for _ in range(3):
        a = torch.rand(10)[: env.action_spec.shape[-1]] * 2 - 1
        td["action"] = torch.stack([a, a[act_perm]])
        nxt = env.step(td)["next"]
        o = nxt["observation"]
        np.testing.assert_allclose(o[1].numpy(), o[0][obs_perm].numpy(), atol=1e-4)
        assert nxt["reward"][0].item() == pytest.approx(nxt["reward"][1].item(), abs=1e-4)
        td = nxt


def run_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "runners.train", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize(
    "args,words",
    [
        (["no_such_key=1"], ["no_such_key"]),
        (["controller=pid"], ["pid", "mc", "fi300"]),
        (["total_frames=50"], ["total_frames=50", "warm-up"]),
        (["eval.interval=0"], ["eval.interval", "0"]),
        (["freq=7"], ["freq 7", "allowed"]),
        (["task=biped", "obs=partial"], ["partial", "biped"]),
        (["seed=-1"], ["seed", "-1"]),
        (["seed=abc"], ["seed", "'abc'"]),
        (["controller=fi", "controller.stiffness=abc"], ["controller.stiffness", "'abc'", "0 < k <= 1800"]),
        (["device=tpu"], ["device 'tpu'", "auto, cpu"]),
        (["algo.precision=fp8"], ["precision 'fp8'", "fp32, bf16"]),
        (["algo.c_nu=30"], ["discount", "c_nu=30", "(0, 1)"]),
    ],
)
def test_bad_config_fails_at_start(tmp_path, args, words):
    proc = run_cli(*TINY, *args, f"hydra.run.dir={tmp_path / 'run'}", timeout=60)
    assert proc.returncode != 0
    message = proc.stderr + proc.stdout
    for word in words:
        assert word in message, message[-2000:]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "run").exists()  # a rejected config leaves no folder (Hydra made one)


@pytest.mark.parametrize("args", [["freq=7"], ["task=biped", "obs=partial"], ["seed=-1"], ["total_frames=50"],
                                  ["algo.precision=fp8"], ["algo.fast_loss=true"], ["seeds=[1,1]"],
                                  ["controller=xyz"], ["obs=blind"], ["cell=null"], ["~controller"],
                                  ["hydra/launcher=jobli"]])
def test_a_bad_value_is_refused_before_torch_loads(tmp_path, args):
    """checks.validate runs before runners.train imports torch and the learners (~5 s): the
    refusal is one line within about a second. `-X importtime` lists every module imported."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "runners.train", *TINY, *args,
                           f"hydra.run.dir={tmp_path / 'run'}"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr[-2000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, proc.stderr[-2000:]
    imported = {line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}
    assert "omegaconf" in imported  # the listing is there
    assert not {"torch", "mujoco", "torchrl"} & imported, errors[0]
    assert not (tmp_path / "run").exists()


def read_frames(path):
    with open(path) as f:
        return [int(r["frames"]) for r in csv.DictReader(f)]


def test_kill_and_resume_continues_without_gaps(tmp_path):
    run = tmp_path / "run"
    args = [*TINY, "total_frames=800", "checkpoint.interval=100", "eval.interval=200", f"hydra.run.dir={run}"]
    proc = subprocess.Popen([sys.executable, "-m", "runners.train", *args], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline:
        if (run / "metrics.csv").exists() and len(read_frames(run / "metrics.csv")) >= 7:
            break
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (run / "results.json").exists(), "killed too late to test resume"
    before = read_frames(run / "metrics.csv")
    assert (run / "checkpoint.pt").exists()
    ckpt = torch.load(run / "checkpoint.pt", weights_only=False)["frames"]
    assert 0 < ckpt < 800

    done = run_cli(*args)
    assert done.returncode == 0, done.stderr[-2000:]
    frames = read_frames(run / "metrics.csv")
    assert frames == list(range(50, 801, 50)), frames
    assert frames[: len([f for f in before if f <= ckpt])] == [f for f in before if f <= ckpt]
    assert f"from frame {ckpt}" in (run / "train.log").read_text()
    results = json.loads((run / "results.json").read_text())
    assert results["total_frames"] == 800 and results["episodes"] == 2

    # a finished run is skipped; a different config is refused
    again = run_cli(*args)
    assert again.returncode == 0 and read_frames(run / "metrics.csv") == frames
    other = run_cli(*args, "algo.lr=0.001")
    assert other.returncode == 2 and "algo.lr" in other.stderr


def test_same_seed_same_first_frames(tmp_path):
    cfg = cfg_of(*TINY, "total_frames=1000", "eval.interval=500")
    a = train.run_one(cfg, tmp_path / "a")
    b = train.run_one(cfg, tmp_path / "b")
    assert a["normalized_return_mean"] == b["normalized_return_mean"]

    def rows(p):
        with open(p / "metrics.csv") as f:
            return [{k: v for k, v in r.items() if k not in ("wall_time_s", "fps")} for r in csv.DictReader(f)]

    ra, rb = rows(tmp_path / "a"), rows(tmp_path / "b")
    assert len(ra) == 20 and ra == rb
    assert ra[-1]["loss_qvalue"] != ""
    train.run_one(cfg_of(*TINY, "total_frames=1000", "eval.interval=500", "seed=1"), tmp_path / "c")
    assert rows(tmp_path / "c") != ra


def test_nan_loss_stops_and_keeps_last_checkpoint(tmp_path, monkeypatch):
    from muscoord.packed_sac import PackedSAC

    real = PackedSAC.update
    calls = {"n": 0}

    def poisoned(self, batch):
        calls["n"] += 1
        out = real(self, batch)
        if calls["n"] > 250:  # the 251st update: the first of the block of frames 351-400
            out["loss_qvalue"] = torch.full_like(out["loss_qvalue"], float("nan"))
        return out

    monkeypatch.setattr(PackedSAC, "update", poisoned)
    cfg = cfg_of(*TINY, "total_frames=1000", "checkpoint.interval=100", "eval.interval=1000")
    with pytest.raises(TrainingError, match="non-finite loss_qvalue at frame 400.*frame 300"):
        train.run_one(cfg, tmp_path / "run")
    assert torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)["frames"] == 300
    assert "non-finite loss_qvalue" in (tmp_path / "run" / "train.log").read_text()


@pytest.mark.parametrize("overrides", [["task=biped", "obs=nominal"], ["task=biped", "obs=substituted"],
                                       ["obs=delayed", "freq=5"]])
def test_small_runs_leave_their_files(tmp_path, overrides):
    run = tmp_path / "run"
    proc = run_cli(*TINY, *overrides, "total_frames=300", "eval.interval=150", f"hydra.run.dir={run}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("config.yaml", "metrics.csv", "checkpoint.pt", "results.json"):
        assert (run / name).exists(), name
    results = json.loads((run / "results.json").read_text())
    for key in ("success_rate", "normalized_return_mean", "normalized_return_std", "episodes",
                "unstable_episodes", "task", "controller", "obs", "freq", "seed", "total_frames"):
        assert key in results
    with (run / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    ended = [r for r in rows if r["episodes"]]
    assert ended and all(0 <= int(r["unstable_episodes"]) <= int(r["episodes"]) for r in ended)
    ev = subprocess.run([sys.executable, "-m", "runners.evaluate", f"run={run}", "episodes=3",
                         f"out={tmp_path / 'ev.json'}"], cwd=ROOT, capture_output=True, text=True)
    assert ev.returncode == 0, ev.stderr
    assert json.loads((tmp_path / "ev.json").read_text())["episodes"] == 3


def test_config_error_class_is_raised_for_bad_values(tmp_path):
    with pytest.raises(ConfigError, match="eval.episodes"):
        train.run_one(cfg_of(*TINY, "eval.episodes=0", "total_frames=300"), tmp_path / "x")


def test_wandb_logger_runs_offline(tmp_path):
    cfg = cfg_of(*[o for o in TINY if o != "logger=none"], "logger=wandb", "total_frames=200",
                 "eval.interval=200", "eval.final_stochastic=false")
    train.run_one(cfg, tmp_path / "run")
    runs = list((tmp_path / "run" / "wandb").glob("offline-run-*/*.wandb"))
    assert len(runs) == 1 and "monoped-nominal-20hz-mc-s0" in runs[0].name


def test_evaluation_counts_unstable_episodes(monkeypatch):
    # env 0's simulation reports a blow-up at its third control step: that episode ends,
    # counts as a fall and as unstable; env 1's does not
    from muscoord.bench.env import _standing_action
    from muscoord.evaluation import evaluate

    env = make_env("monoped", "mc", "nominal", freq=20, num_envs=2, seed=0, terrain="flat")
    base, rollout, calls = env.base_env, env.base_env._rollout, []

    def flaky_rollout():
        unstable = rollout()
        calls.append(1)
        if len(calls) == 3:
            unstable[0] = True
        return unstable

    monkeypatch.setattr(base, "_rollout", flaky_rollout)
    stand = _standing_action(env)  # on flat ground the standing monoped lasts the episode
    result = evaluate(lambda td: td.set("action", stand), env, episodes=2)
    assert result["unstable_episodes"] == 1
    assert result["successes"] == [False, True]


def test_old_run_folder_names_the_task_keys_it_lacked(tmp_path, caplog):
    """A run saved before a task key existed loads with today's default for it, and says so."""
    import logging

    from omegaconf import OmegaConf, open_dict

    from muscoord.bench.torchrl_sac import make_sac

    cfg = cfg_of(*TINY)
    sac = make_sac(cfg.algo, obs_dim=11, action_dim=8, gamma=float(cfg.algo.gamma), device="cpu")
    torch.save({"sac": sac.state_dict(), "frames": 0}, tmp_path / "checkpoint.pt")
    OmegaConf.save(cfg, tmp_path / "config.yaml")
    with caplog.at_level(logging.WARNING, logger="muscoord"):
        policies.load_policy(tmp_path)
    assert "defaults" not in caplog.text  # a complete folder: nothing to say
    clip, z = float(cfg.task.qvel_clip), list(cfg.task.healthy.z)
    with open_dict(cfg):
        del cfg.task.qvel_clip
        del cfg.task.healthy.z
    OmegaConf.save(cfg, tmp_path / "config.yaml")
    with caplog.at_level(logging.WARNING, logger="muscoord"):
        loaded, _, _ = policies.load_policy(tmp_path)
    assert f"task.qvel_clip={clip!r}" in caplog.text and "task.healthy.z=" in caplog.text
    assert float(loaded.task.qvel_clip) == clip and list(loaded.task.healthy.z) == z


def test_progress_bar_into_a_log_redraws_rarely(tmp_path, capsys):
    """Into a file or pipe (a Slurm log; pytest's capture is one) every redraw is kept:
    the bar redraws at most once a minute there, not once per collected batch."""
    cfg = cfg_of(*[o for o in TINY if o != "progress=false"], "progress=true", "total_frames=600",
                 "eval.interval=600", "eval.final_stochastic=false")
    train.run_one(cfg, tmp_path / "run")
    err = capsys.readouterr().err
    draws = err.count("frame/s")  # each redraw shows the rate ("?frame/s" before there is one)
    assert 1 <= draws <= 3, err  # opened and closed; 600 frames are 12 batches of 50


def test_a_solo_run_updates_right_after_each_env_step_by_default(tmp_path, monkeypatch):
    """experiment §7: a solo run (a pack of one) takes one gradient step right after each env step
    once past the warm-up; frames_per_batch=50 (the deviation) takes 50 steps, then 50 updates."""
    from muscoord.learners import packed as pack
    from muscoord.packed_sac import PackedSAC

    events = []
    real_step, real_update = pack.step, PackedSAC.update

    def step(*args, **kwargs):
        events.append("S")
        return real_step(*args, **kwargs)

    def update(self, batch):
        events.append("U")
        return real_update(self, batch)

    monkeypatch.setattr(pack, "step", step)
    monkeypatch.setattr(PackedSAC, "update", update)
    per_step = [o for o in TINY if not o.startswith("frames_per_batch")]
    train.run_one(cfg_of(*per_step, "total_frames=200", "eval.interval=200"), tmp_path / "a")
    trace = "".join(events)
    assert trace == "S" * 100 + "SU" * 100, trace[:300]
    events.clear()
    train.run_one(cfg_of(*per_step, "total_frames=200", "eval.interval=200", "frames_per_batch=50"),
                          tmp_path / "b")
    assert "".join(events) == "S" * 100 + ("S" * 50 + "U" * 50) * 2


@pytest.mark.parametrize("override", ["+algo.fast_loss=true", "+algo.compile=true", "+algo.cudagraphs=true",
                                      "+algo.fused_adam=false", "num_envs=2"])
def test_options_of_the_old_learner_are_refused_before_any_folder(tmp_path, override):
    key = override.split("=")[0]
    with pytest.raises(ConfigError, match=re.escape(override.split("=")[0].split(".")[-1])) as err:
        train.run_one(cfg_of(*TINY, override), tmp_path / "run")
    assert "\n" not in str(err.value) and key.split(".")[-1] in str(err.value)
    assert not (tmp_path / "run").exists()
