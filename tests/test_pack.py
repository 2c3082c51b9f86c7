"""Packed training (issue 12): K seeds in one process, each member the run of its own seed.

Tiny budgets: 20 Hz, 300 frames, 32x32 networks, batch 32, warm-up 100, one torch thread
(the CPU is shared; 2 threads on a busy machine make the small matmuls ~20x slower).
"""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from muscoord import packing
from muscoord import train as entry
from muscoord.learners import packed
from muscoord.config import ConfigError
from muscoord.mirror import mirror_indices
from muscoord.packed_sac import PackedSAC
from muscoord.runlock import FolderInUse, RunLock
from muscoord.stopping import RunStopped
from muscoord.rundir import TrainingError
from test_training import cfg_of, read_frames, run_cli

ROOT = Path(__file__).resolve().parent.parent
PACK = ["logger=none", "progress=false", "freq=20", "total_frames=300", "algo.hidden=[32,32]", "algo.batch_size=32",
        "algo.warmup_frames=100", "frames_per_batch=1", "eval.episodes=2", "eval.final_episodes=2",
        "eval.final_stochastic=true", "eval.interval=150", "checkpoint.interval=100", "algo.num_threads=1"]
SOLO_FILES = {"config.yaml", "metrics.csv", "checkpoint.pt", "checkpoint.prev.pt", "results.json", "episodes.csv",
              "train.log", "run.lock", "results_at",  # results_at/: the full evaluation at total_frames too (issue 19)
              "precision.json"}  # the precision it started with, kept on resume (issue 28)
NUMBERS = ["episodes", "unstable_episodes", "train_return", "train_healthy", "train_forward", "train_ctrl",
           "train_knee", "eval_return", "eval_success_rate", "loss_actor", "loss_qvalue", "loss_alpha", "alpha",
           "entropy"]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def train(folder: Path, seeds, *overrides):
    """run_pack of `seeds` with member folders folder/seed<s>."""
    return entry.run(cfg_of(*PACK, *overrides), [folder / f"seed{s}" for s in seeds], seeds)


def rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


def without_clock(table):
    return [{k: v for k, v in r.items() if k not in ("wall_time_s", "fps")} for r in table]


def snapshot(folder: Path) -> dict:
    """Every file under folder: its bytes and mtime (ns)."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}


def assert_close_rows(a, b):
    assert [r["frames"] for r in a] == [r["frames"] for r in b]
    for ra, rb in zip(a, b):
        for key in NUMBERS:
            assert (ra[key] == "") == (rb[key] == ""), (ra["frames"], key)
            if ra[key] != "":
                assert float(ra[key]) == pytest.approx(float(rb[key]), rel=1e-4, abs=1e-6), (ra["frames"], key)


@pytest.fixture(scope="module")
def packs(tmp_path_factory):
    """Seed 3 trained in packs [3], [1, 3], [3, 1], and [3, 1] again (module-wide, ~10 s)."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("packs")
    out = {}
    for name, seeds in (("alone", [3]), ("after1", [1, 3]), ("first", [3, 1]), ("again", [3, 1])):
        out[name] = (root / name, train(root / name, seeds))
    return out


# ---------------------------------------------------------------------------- the files
def test_every_member_leaves_the_files_of_its_solo_run(packs):
    folder, results = packs["first"]
    assert [r["seed"] for r in results] == [3, 1]
    for index, seed in enumerate((3, 1)):
        run = folder / f"seed{seed}"
        assert {p.name for p in run.iterdir()} == SOLO_FILES
        saved = OmegaConf.load(run / "config.yaml")
        assert saved.seed == seed and saved.get("seeds") is None and "provenance" in saved
        assert saved.run_name == f"monoped-nominal-20hz-mc-s{seed}"
        on_disk = json.loads((run / "results.json").read_text())
        assert on_disk == json.loads(json.dumps(results[index]))
        for key in ("success_rate", "normalized_return_mean", "normalized_return_std", "episodes", "seed",
                    "total_frames", "stochastic_success_rate", "body_mass_kg", "provenance"):
            assert key in on_disk, key
        assert on_disk["seed"] == seed and on_disk["total_frames"] == 300 and on_disk["episodes"] == 2
        ckpt = torch.load(run / "checkpoint.pt", weights_only=False)
        assert ckpt["frames"] == 300 and ckpt["config"]["seed"] == seed
        assert ckpt["packed_sac"]["seed"] == seed and ckpt["replay"]["seed"] == seed
        assert ckpt["packed_sac"]["step"] == 200  # one update per frame after the 100 warm-up frames
        assert ckpt["replay"]["size"] == 300
        assert torch.load(run / "checkpoint.prev.pt", weights_only=False)["frames"] == 200
        table = rows(run)
        assert [int(r["frames"]) for r in table] == list(range(50, 301, 50))
        assert [r["frames"] for r in table if r["eval_return"] != ""] == ["150", "300"]
        assert all(r["loss_qvalue"] == "" for r in table[:2]) and all(r["loss_qvalue"] != "" for r in table[2:])
        log = (run / "train.log").read_text()
        assert f"(member {index})" in log and log.count("final: success") == 1
        assert f"member {1 - index}" not in log


def test_a_members_checkpoint_gives_back_its_policy(packs):
    """member_policy(checkpoint) acts as the member's policy did: the final evaluation again."""
    from muscoord.evaluation import eval_seeds, evaluate
    from muscoord.make import build_env

    run = packs["first"][0] / "seed1"
    cfg = OmegaConf.load(run / "config.yaml")
    policy = packed.member_policy(cfg.algo, torch.load(run / "checkpoint.pt", weights_only=False))
    env = build_env(cfg, num_envs=int(cfg.eval.episodes), seed=eval_seeds(1, int(cfg.eval.seed_offset)).final)
    again = evaluate(policy, env, int(cfg.eval.final_episodes))
    results = json.loads((run / "results.json").read_text())
    assert again["returns"] and again["return_mean"] == pytest.approx(results["return_mean"], rel=1e-6)


def test_runners_evaluate_reads_a_member_as_it_reads_a_solo_run(packs, tmp_path):
    """`python -m runners.evaluate run=<member folder>` (through policies.load_policy) on the
    member's final terrains gives its results.json again; no change in how it is called."""
    from muscoord.evaluation import eval_seeds

    run = packs["first"][0] / "seed1"
    results = json.loads((run / "results.json").read_text())
    final_seed = eval_seeds(1, int(OmegaConf.load(run / "config.yaml").eval.seed_offset)).final
    out = tmp_path / "evaluation.json"
    proc = subprocess.run([sys.executable, "-m", "runners.evaluate", f"run={run}", "episodes=2",
                           f"seed={final_seed}", f"out={out}"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    again = json.loads(out.read_text())
    assert again["trained_frames"] == 300
    assert again["return_mean"] == pytest.approx(results["return_mean"], rel=1e-6)
    assert again["success_rate"] == results["success_rate"]


# ---------------------------------------------------------------------------- independence
def test_a_member_does_not_depend_on_its_pack(packs):
    alone = packs["alone"][0] / "seed3"
    for name in ("after1", "first"):
        other = packs[name][0] / "seed3"
        assert_close_rows(rows(alone), rows(other))
        a = torch.load(alone / "checkpoint.pt", weights_only=False)["replay"]["fields"]
        b = torch.load(other / "checkpoint.pt", weights_only=False)["replay"]["fields"]
        for key in a:  # the warm-up's transitions bit for bit, the rest to float rounding
            assert torch.equal(a[key][:100], b[key][:100]), key
            torch.testing.assert_close(a[key], b[key], rtol=1e-4, atol=1e-5)
    assert json.loads((alone / "results.json").read_text())["normalized_return_mean"] == pytest.approx(
        json.loads((packs["first"][0] / "seed3" / "results.json").read_text())["normalized_return_mean"], rel=1e-4)
    # and the members of one pack are different runs
    assert rows(packs["first"][0] / "seed1")[0]["train_return"] != rows(alone)[0]["train_return"]


def test_the_same_pack_twice_gives_the_same_numbers(packs):
    for seed in (3, 1):
        first, again = (without_clock(rows(packs[n][0] / f"seed{seed}")) for n in ("first", "again"))
        assert first == again and len(first) == 6


def test_a_member_resumed_beside_a_fresh_one_goes_on_as_alone(tmp_path, packs, monkeypatch):
    """Seed 3 stopped at frame 150, resumed alone and beside a fresh seed 1 (in its warm-up
    while seed 3 acts and learns): seed 3's rows after the resume are the same."""
    stop_at_update(monkeypatch, 50)  # frame 150
    with pytest.raises(RunStopped):
        train(tmp_path / "stopped", [3])
    monkeypatch.undo()
    for name in ("alone", "beside"):
        shutil.copytree(tmp_path / "stopped" / "seed3", tmp_path / name / "seed3")
    train(tmp_path / "alone", [3])
    train(tmp_path / "beside", [1, 3])
    assert_close_rows(rows(tmp_path / "alone" / "seed3"), rows(tmp_path / "beside" / "seed3"))
    assert "from frame 150" in (tmp_path / "beside" / "seed3" / "train.log").read_text()
    # the fresh member is the run its seed makes in any pack
    assert_close_rows(rows(tmp_path / "beside" / "seed1"), rows(packs["after1"][0] / "seed1"))


# ---------------------------------------------------------------------------- stops
def stop_at_update(monkeypatch, n, signum=signal.SIGTERM):
    """The n-th PackedSAC.update sends this process `signum` (as Slurm's SIGTERM would)."""
    real, calls = PackedSAC.update, {"n": 0}

    def update(self, batch):
        calls["n"] += 1
        if calls["n"] == n:
            os.kill(os.getpid(), signum)
        return real(self, batch)

    monkeypatch.setattr(PackedSAC, "update", update)


def test_a_signal_checkpoints_every_member_and_the_pack_resumes(tmp_path, monkeypatch):
    stop_at_update(monkeypatch, 73)  # in the update after frame 173
    with pytest.raises(RunStopped, match="SIGTERM") as stopped:
        train(tmp_path, [0, 1])
    assert stopped.value.exit_code == 128 + signal.SIGTERM
    for seed in (0, 1):
        run = tmp_path / f"seed{seed}"
        assert torch.load(run / "checkpoint.pt", weights_only=False)["frames"] == 173
        assert "stopped by SIGTERM at frame 173" in (run / "train.log").read_text()
        assert read_frames(run / "metrics.csv") == [50, 100, 150, 173]
        assert not (run / "results.json").exists()
    monkeypatch.undo()
    # seed 0's latest checkpoint is unreadable: it goes on from its previous one (frame 100),
    # seed 1 from frame 173, each counting its own frames; the fallback is in seed 0's log only
    (tmp_path / "seed0" / "checkpoint.pt").write_bytes(b"torn")
    train(tmp_path, [0, 1])
    assert read_frames(tmp_path / "seed0" / "metrics.csv") == [50, 100, 150, 200, 250, 300]
    assert read_frames(tmp_path / "seed1" / "metrics.csv") == [50, 100, 150, 173, 200, 250, 300]
    for seed, start in ((0, 100), (1, 173)):
        run = tmp_path / f"seed{seed}"
        assert json.loads((run / "results.json").read_text())["seed"] == seed
        log = (run / "train.log").read_text()
        assert f"from frame {start}" in log
        assert ("previous checkpoint" in log) == (seed == 0)
        assert torch.load(run / "checkpoint.pt", weights_only=False)["packed_sac"]["step"] == 200


def test_a_pack_stopped_by_sigterm_and_resumed_is_the_straight_run_number_for_number(tmp_path, monkeypatch):
    """A long run is stopped by SIGTERM between checkpoints (a session's end) and resumed by the
    same command: every learning number after the stop, and every evaluation, is the straight
    run's to the last digit. The stop adds a metrics row (frame 173), and the next row (200)
    averages over 173-200 instead of 150-200; every row after it is the straight run's."""
    train(tmp_path / "straight", [0, 1])
    stop_at_update(monkeypatch, 73)
    with pytest.raises(RunStopped, match="SIGTERM"):
        train(tmp_path / "stopped", [0, 1])
    monkeypatch.undo()
    train(tmp_path / "stopped", [0, 1])
    clock = {"wall_time_s", "fps", "provenance"}  # what two runs of the same numbers may differ in
    for seed in (0, 1):
        straight, resumed = tmp_path / "straight" / f"seed{seed}", tmp_path / "stopped" / f"seed{seed}"
        kept = [r for r in without_clock(rows(resumed)) if r["frames"] not in ("173", "200")]
        assert kept == [r for r in without_clock(rows(straight)) if r["frames"] != "200"], seed
        assert [r["frames"] for r in kept] == ["50", "100", "150", "250", "300"]
        for name in ("results.json", "results_at/300.json"):
            a, b = (json.loads((run / name).read_text()) for run in (straight, resumed))
            assert {k: v for k, v in a.items() if k not in clock} == {k: v for k, v in b.items() if k not in clock}
        assert (straight / "episodes.csv").read_bytes() == (resumed / "episodes.csv").read_bytes()


def test_nan_in_one_member_stops_it_alone(tmp_path, packs, monkeypatch):
    """Seed 3's actor weights turn NaN in the update after frame 250: seed 3 stops there
    with its frame-200 checkpoint kept and the reason in its train.log; seed 1 trains on,
    the run it would be in any pack."""
    real, calls = PackedSAC.update, {"n": 0}

    def poisoned(self, batch):
        calls["n"] += 1
        if calls["n"] == 150:
            with torch.no_grad():
                self.actor[0][0][self.seeds.index(3)].fill_(float("nan"))
        return real(self, batch)

    monkeypatch.setattr(PackedSAC, "update", poisoned)
    with pytest.raises(TrainingError, match=r"1 of 2 members stopped: seed 3: non-finite .* at frame 250.*frame 200"):
        train(tmp_path, [1, 3])
    nan_run, good_run = tmp_path / "seed3", tmp_path / "seed1"
    assert torch.load(nan_run / "checkpoint.pt", weights_only=False)["frames"] == 200
    assert not (nan_run / "results.json").exists()
    assert "non-finite" in (nan_run / "train.log").read_text()
    assert "non-finite" not in (good_run / "train.log").read_text()
    assert json.loads((good_run / "results.json").read_text())["seed"] == 1
    assert without_clock(rows(good_run)) == without_clock(rows(packs["after1"][0] / "seed1"))


# ---------------------------------------------------------------------------- skip and refuse
def test_a_partly_done_pack_trains_only_the_rest(tmp_path, packs):
    shutil.copytree(packs["alone"][0] / "seed3", tmp_path / "seed3")
    before = snapshot(tmp_path / "seed3")
    results = train(tmp_path, [3, 2])
    assert snapshot(tmp_path / "seed3") == before
    assert results[0] == json.loads((tmp_path / "seed3" / "results.json").read_text())
    assert results[1]["seed"] == 2 and (tmp_path / "seed2" / "results.json").exists()
    assert "training seed 2 from frame 0" in (tmp_path / "seed2" / "train.log").read_text()  # alone
    assert train(tmp_path, [3, 2]) == results  # all complete: nothing trains
    assert snapshot(tmp_path / "seed3") == before


def test_a_member_of_another_config_refuses_the_whole_pack(tmp_path):
    other = tmp_path / "seed2"
    other.mkdir()
    OmegaConf.save(packing.member_config(cfg_of(*PACK, "algo.lr=0.001"), 2), other / "config.yaml", resolve=True)
    before = snapshot(tmp_path)
    with pytest.raises(ConfigError, match=r"nothing was written: seed 2: .*algo\.lr: 0\.001 -> 0\.0003"):
        train(tmp_path, [1, 2])
    assert snapshot(tmp_path) == before and not (tmp_path / "seed1").exists()


def test_a_checkpoint_of_the_old_solo_loop_is_refused_by_name(tmp_path):
    solo = tmp_path / "seed2"
    solo.mkdir()
    OmegaConf.save(packing.member_config(cfg_of(*PACK), 2), solo / "config.yaml", resolve=True)
    torch.save({"sac": {}, "frames": 100, "wall_time_s": 1.0}, solo / "checkpoint.pt")
    before = snapshot(solo)
    with pytest.raises(ConfigError, match="seed2 holds a checkpoint .frame 100. of the old TorchRL Collector loop"):
        train(tmp_path, [1, 2])
    with pytest.raises(ConfigError, match="seed2 holds a checkpoint .frame 100. of the old TorchRL Collector loop"):
        entry.run_one(packing.member_config(cfg_of(*PACK), 2), solo)  # a solo run (a pack of one) too
    assert not (tmp_path / "seed1").exists()
    assert {k: v for k, v in snapshot(solo).items() if k not in ("run.lock", "train.log")} == before


def test_a_member_folder_in_use_refuses_the_pack(tmp_path):
    (tmp_path / "seed2").mkdir()
    with RunLock(tmp_path / "seed2"):  # another process's lock (flock is per open file)
        with pytest.raises(FolderInUse, match="seed2 is in use"):
            train(tmp_path, [1, 2])
    assert not (tmp_path / "seed1").exists()  # made for this pack, removed again


@pytest.mark.parametrize("seeds,words", [([], ["empty"]), ([1, 1], ["repeats"]), ([1, "a"], ["'a'"]),
                                         ([1, 2.5], ["2.5"])])
def test_bad_seeds_are_refused_before_any_folder(tmp_path, seeds, words):
    with pytest.raises(ConfigError) as err:
        entry.run(cfg_of(*PACK), [tmp_path / f"m{i}" for i in range(len(seeds))], seeds)
    for word in words:
        assert word in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_command_line_seeds_and_folders():
    cfg = OmegaConf.create({"seed": 0, "seeds": [4, 2]})
    assert packing.command_line_seeds(cfg, {"seeds", "freq"}) == [4, 2]
    assert packing.command_line_seeds(OmegaConf.create({"seed": 3, "seeds": None}), {"seed"}) is None
    with pytest.raises(ConfigError, match=r"seeds=\[4, 2\] and seed=0 given together"):
        packing.command_line_seeds(cfg, {"seeds", "seed"})
    for bad, word in (([], "empty"), ([1, 1], "repeats"), (["a"], "'a'"), (3, "must be a list")):
        with pytest.raises(ConfigError, match=word):
            packing.command_line_seeds(OmegaConf.create({"seed": 0, "seeds": bad}), {"seeds"})
    pack_dir, members = packing.pack_folders(Path("/r/monoped/nominal/5hz/mc/seed0"), [4, 2])
    assert pack_dir == Path("/r/monoped/nominal/5hz/mc/seeds4-2")
    assert members == [Path("/r/monoped/nominal/5hz/mc/seed4"), Path("/r/monoped/nominal/5hz/mc/seed2")]


def test_bad_pack_arguments_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="2 seeds .* 1 run folders"):
        entry.run(cfg_of(*PACK), [tmp_path / "a"], [1, 2])
    with pytest.raises(ConfigError, match="repeat a folder"):
        entry.run(cfg_of(*PACK), [tmp_path / "a", tmp_path / "a"], [1, 2])
    with pytest.raises(ConfigError, match="num_envs=2"):
        entry.run(cfg_of(*PACK, "num_envs=2"), [tmp_path / "a"], [1])
    with pytest.raises(ConfigError, match="algo=sb3_sac trains one seed per process"):
        sb3 = [o for o in PACK if not o.startswith("algo.num_threads")]
        entry.run(cfg_of(*sb3, "algo=sb3_sac"), [tmp_path / "a"], [1])
    with pytest.raises(ConfigError, match="eval.episodes"):
        entry.run(cfg_of(*PACK, "eval.episodes=0"), [tmp_path / "a"], [1])
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------- schedule, biped
def test_blocks_of_frames_take_as_many_updates(tmp_path):
    """frames_per_batch=50: 50 env steps, then 50 updates; the same number of updates in the end."""
    train(tmp_path, [0], "frames_per_batch=50")
    ckpt = torch.load(tmp_path / "seed0" / "checkpoint.pt", weights_only=False)
    assert ckpt["packed_sac"]["step"] == 200 and ckpt["frames"] == 300
    assert read_frames(tmp_path / "seed0" / "metrics.csv") == list(range(50, 301, 50))


@pytest.mark.parametrize("overrides,saved", [
    (["obs=delayed"], {"obs.name": "delayed"}),
    (["controller=fi300", "obs=substituted"], {"controller.tag": "fi300", "obs.name": "substituted"}),
    (["algo.precision=bf16"], {"algo.precision": "bf16"}),
])
def test_other_conditions_and_precisions_train(tmp_path, overrides, saved):
    train(tmp_path, [0, 1], "total_frames=150", "eval.interval=150", "checkpoint.interval=150",
          "eval.final_stochastic=false", *overrides)
    for seed in (0, 1):
        run = tmp_path / f"seed{seed}"
        last = rows(run)[-1]
        assert last["frames"] == "150" and np.isfinite(float(last["loss_qvalue"]))
        config = OmegaConf.load(run / "config.yaml")
        assert {key: OmegaConf.select(config, key) for key in saved} == saved


def test_biped_members_store_every_transition_mirrored(tmp_path):
    train(tmp_path, [0, 1], "task=biped", "freq=10", "total_frames=150", "checkpoint.interval=150",
          "eval.interval=150", "eval.final_stochastic=false")
    cfg = cfg_of(*PACK, "task=biped")
    obs_perm, act_perm = mirror_indices(cfg.task, "mc", "nominal")
    for seed in (0, 1):
        replay = torch.load(tmp_path / f"seed{seed}" / "checkpoint.pt", weights_only=False)["replay"]
        assert replay["size"] == 300  # 150 frames, each stored twice
        f = replay["fields"]
        assert torch.equal(f["observation"][1::2], f["observation"][0::2][:, obs_perm])
        assert torch.equal(f["next_observation"][1::2], f["next_observation"][0::2][:, obs_perm])
        assert torch.equal(f["action"][1::2], f["action"][0::2][:, act_perm])
        assert torch.equal(f["reward"][1::2], f["reward"][0::2])
        assert not torch.equal(f["observation"][1::2], f["observation"][0::2])


def test_each_member_has_its_own_logger_and_one_bar_covers_the_pack(tmp_path, capsys):
    """logger=csv: TorchRL's CSV logs of each member in its own folder, under its own run name;
    the progress bar counts the frames of every member, and into a log redraws rarely."""
    train(tmp_path, [0, 1], "logger=csv", "progress=true", "eval.final_stochastic=false")
    for seed in (0, 1):
        scalars = tmp_path / f"seed{seed}" / "csv" / f"monoped-nominal-20hz-mc-s{seed}" / "scalars"
        assert len((scalars / "fps.csv").read_text().splitlines()) == 6
        final = json.loads((tmp_path / f"seed{seed}" / "results.json").read_text())["success_rate"]
        assert (scalars / "final" / "success_rate.csv").read_text().splitlines() == [f"300,{final}"]
    err = capsys.readouterr().err
    assert "monoped-nominal-20hz-mc-seeds0-1" in err and "600/600" in err
    assert 1 <= err.count("frame/s") <= 3, err


# ---------------------------------------------------------------------------- kill -9
KILLABLE = textwrap.dedent("""
    import sys, torch
    from pathlib import Path
    from hydra import compose, initialize_config_dir
    from muscoord.config import CONF_DIR
    from muscoord.train import run
    torch.set_num_threads(1)
    folder, overrides = Path(sys.argv[1]), sys.argv[2:]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    run(cfg, [folder / "seed0", folder / "seed1"], [0, 1])
""")


def test_kill_9_and_resume_of_a_pack(tmp_path):
    overrides = [*PACK, "total_frames=400", "eval.interval=200"]
    proc = subprocess.Popen([sys.executable, "-c", KILLABLE, str(tmp_path), *overrides], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not (tmp_path / "seed1" / "checkpoint.prev.pt").exists():
        time.sleep(0.05)  # two checkpoints of the last member: frame 200 reached
    proc.kill()
    proc.wait()
    assert (tmp_path / "seed1" / "checkpoint.pt").exists(), "no checkpoint before the kill"
    assert not (tmp_path / "seed0" / "results.json").exists(), "killed too late to test resume"
    before = {s: read_frames(tmp_path / f"seed{s}" / "metrics.csv") for s in (0, 1)}
    entry.run(cfg_of(*overrides), [tmp_path / "seed0", tmp_path / "seed1"], [0, 1])
    for seed in (0, 1):
        run = tmp_path / f"seed{seed}"
        frames = read_frames(run / "metrics.csv")
        assert frames[-1] == 400 and all(a < b for a, b in zip(frames, frames[1:])), frames
        assert frames == list(range(50, 401, 50)) and len(before[seed]) >= 4
        log = (run / "train.log").read_text()
        assert "resuming" in log and "took over the lock" in log
        assert json.loads((run / "results.json").read_text())["total_frames"] == 400


# ---------------------------------------------------------------------------- the command line
CLI = [o for o in PACK if o != "frames_per_batch=1"]  # a pack's default: one update per env step


def test_seeds_on_the_command_line_train_a_pack(tmp_path):
    proc = run_cli(*CLI, "total_frames=200", "eval.interval=100", "eval.final_stochastic=false", "seeds=[2,1]",
                   f"hydra.run.dir={tmp_path / 'seed0'}", timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seed1", "seed2", "seeds2-1"]  # Hydra's seed0: removed
    for seed in (2, 1):
        run = tmp_path / f"seed{seed}"
        assert json.loads((run / "results.json").read_text())["seed"] == seed
        config = OmegaConf.load(run / "config.yaml")
        assert (config.seed, config.seeds, config.frames_per_batch) == (seed, None, 1)
        assert f"{run}: success" in proc.stdout
    pack = tmp_path / "seeds2-1"
    assert sorted(p.name for p in pack.iterdir()) == [".hydra", "pack.log"]
    assert "seeds=[2,1]" in (pack / ".hydra" / "overrides.yaml").read_text()
    log = (pack / "pack.log").read_text()
    assert "muscoord.pack.seed2" in log and "muscoord.pack.seed1" in log


@pytest.mark.parametrize("args,words", [
    (["seeds=[]"], ["seeds is empty"]),
    (["seeds=[1,1]"], ["repeats a seed"]),
    (["seeds=[1,a]"], ["'a'", "integer"]),
    (["seeds=[1,2]", "seed=3"], ["seeds=[1, 2] and seed=3 given together"]),
])
def test_bad_seeds_on_the_command_line_write_nothing(tmp_path, args, words):
    proc = run_cli(*CLI, *args, f"hydra.run.dir={tmp_path / 'seed0'}", timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    last = [line for line in proc.stderr.splitlines() if line.strip()][-1]
    assert last.startswith("error: ") and "Traceback" not in proc.stderr
    for word in words:
        assert word in last, last
    assert list(tmp_path.iterdir()) == []

