"""One run-folder contract for every learner (muscoord.rundir, muscoord.bookkeeping), and the
mends of issue 18: pack members inside a named run dir, freq=0 named in one line."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from muscoord import packing, train
from muscoord.checks import validate
from muscoord.config import ConfigError, load_group
from muscoord.packed_sac import PackedSAC
from muscoord.rundir import TrainingError
from test_training import cfg_of, run_cli

pytest.importorskip("stable_baselines3")
import stable_baselines3  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SMALL = ["logger=none", "progress=false", "freq=20", "total_frames=300", "algo.hidden=[32,32]",
         "algo.batch_size=32", "algo.warmup_frames=100", "eval.interval=100", "eval.episodes=2",
         "eval.final_episodes=2", "checkpoint.interval=100", "metrics_interval=50"]
LEARNERS = {"sac": [], "sb3_sac": ["algo=sb3_sac"]}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def columns_and_frames(run: Path):
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    return list(rows[0]), [int(r["frames"]) for r in rows], [r["eval_success_rate"] != "" for r in rows]


def test_both_learners_leave_the_same_files_columns_and_cadence(tmp_path):
    seen = {}
    for algo, extra in LEARNERS.items():
        run = tmp_path / algo
        results = train.run_one(cfg_of(*SMALL, *extra), run)
        assert results["total_frames"] == 300
        files = sorted(p.name for p in run.iterdir())
        seen[algo] = (files, *columns_and_frames(run))
    (files_a, cols_a, frames_a, evals_a), (files_b, cols_b, frames_b, evals_b) = seen["sac"], seen["sb3_sac"]
    assert files_a == files_b == ["checkpoint.prev.pt", "checkpoint.pt", "config.yaml", "episodes.csv",
                                  "metrics.csv", "precision.json", "results.json", "results_at", "run.lock", "train.log"]
    assert cols_a == cols_b  # the same columns in the same order
    assert frames_a == frames_b == [50, 100, 150, 200, 250, 300]  # a row every metrics_interval frames
    assert evals_a == evals_b == [False, True, False, True, False, True]  # an evaluation every eval.interval


def poison_sac(monkeypatch, after: int):
    real, calls = PackedSAC.update, {"n": 0}

    def poisoned(self, batch):
        calls["n"] += 1
        out = real(self, batch)
        if calls["n"] > after:
            out["loss_qvalue"] = torch.full_like(out["loss_qvalue"], float("nan"))
        return out

    monkeypatch.setattr(PackedSAC, "update", poisoned)


def poison_sb3(monkeypatch, after: int):
    real, calls = stable_baselines3.SAC.train, {"n": 0}

    def poisoned(self, gradient_steps, batch_size=64):
        real(self, gradient_steps, batch_size)
        calls["n"] += 1
        if calls["n"] > after:
            self.logger.name_to_value["train/critic_loss"] = float("nan")

    monkeypatch.setattr(stable_baselines3.SAC, "train", poisoned)


@pytest.mark.parametrize("algo", list(LEARNERS))
def test_a_nan_stop_reads_the_same_for_both_learners(tmp_path, monkeypatch, algo):
    """The 151st update (frame 251: the first update follows frame 101) turns non-finite."""
    (poison_sac if algo == "sac" else poison_sb3)(monkeypatch, after=150)
    run = tmp_path / "run"
    with pytest.raises(TrainingError) as err:
        train.run_one(cfg_of(*SMALL, *LEARNERS[algo], "total_frames=400"), run)
    assert str(err.value) == (f"non-finite loss_qvalue at frame 251; stopped. Last good checkpoint: frame 200 "
                              f"({run / 'checkpoint.pt'}), kept unchanged.")
    assert torch.load(run / "checkpoint.pt", weights_only=False)["frames"] == 200
    assert str(err.value) in (run / "train.log").read_text()
    assert not (run / "results.json").exists()


@pytest.mark.parametrize("algo", list(LEARNERS))
def test_a_refused_folder_reads_the_same_for_both_learners(tmp_path, algo):
    run = tmp_path / "run"
    train.run_one(cfg_of(*SMALL, *LEARNERS[algo], "total_frames=150"), run)
    before = {p.name: p.stat().st_mtime_ns for p in run.iterdir()}
    with pytest.raises(ConfigError) as err:
        train.run_one(cfg_of(*SMALL, *LEARNERS[algo], "total_frames=150", "algo.lr=0.001"), run)
    assert str(err.value) == (f"{run} holds a run with a different config; refusing to resume it. "
                              f"Differences (saved -> now): algo.lr: 0.0003 -> 0.001. Use another hydra.run.dir.")
    assert {p.name: p.stat().st_mtime_ns for p in run.iterdir()} == before  # nothing touched


# ---------------------------------------------------------------------------- mend: pack folders
def test_pack_folders_inside_a_named_run_dir():
    """A run dir that is not the default .../seed<s> layout holds the pack: its members and record."""
    assert packing.pack_folders(Path("outputs/expA"), [0, 1]) == (
        Path("outputs/expA/seeds0-1"), [Path("outputs/expA/seed0"), Path("outputs/expA/seed1")])
    assert packing.pack_folders(Path("outputs/runs/monoped/nominal/5hz/mc/seed0"), [0, 1]) == (
        Path("outputs/runs/monoped/nominal/5hz/mc/seeds0-1"),
        [Path("outputs/runs/monoped/nominal/5hz/mc/seed0"), Path("outputs/runs/monoped/nominal/5hz/mc/seed1")])


def test_two_named_packs_of_the_same_seeds_keep_their_own_members(tmp_path):
    tiny = [*SMALL, "total_frames=120", "eval.interval=120", "checkpoint.interval=120"]
    for name, lr in (("expA", "0.0003"), ("expB", "0.001")):
        proc = run_cli(*tiny, f"algo.lr={lr}", "seeds=[0,1]", f"hydra.run.dir={tmp_path / name}")
        assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("expA", "expB"):
        assert sorted(p.name for p in (tmp_path / name).iterdir()) == ["seed0", "seed1", "seeds0-1"]
        for seed in (0, 1):
            assert (tmp_path / name / f"seed{seed}" / "results.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["expA", "expB"]  # nothing beside the named folders


# ---------------------------------------------------------------------------- mend: freq=0
def test_freq_0_is_named_with_the_allowed_frequencies(tmp_path):
    with pytest.raises(ConfigError, match=r"^freq 0 Hz does not divide the 600 Hz simulation rate; allowed \(Hz\): "
                                          r"1, 2, 3, 4, 5, 6"):
        validate(cfg_of("freq=0"))
    proc = subprocess.run([sys.executable, "-m", "runners.train", "freq=0", "logger=none",
                           f"hydra.run.dir={tmp_path / 'run'}"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("error: freq 0 Hz does not divide the 600 Hz")
    assert "ZeroDivisionError" not in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("override", ["algo.fast_loss=true", "algo.cudagraphs=true"])
def test_the_old_learners_options_left_the_config_and_are_refused_in_one_line(tmp_path, override):
    """conf/algo/sac.yaml no longer has the TorchRL SACLoss learner's keys; passing one is
    today's one-line refusal, not Hydra's 'not in struct'."""
    assert override.split("=")[0].split(".")[1] not in load_group("algo", "sac")
    proc = subprocess.run([sys.executable, "-m", "runners.train", override, f"hydra.run.dir={tmp_path / 'run'}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {override}: runs train with the packed learner"), lines
    if override.startswith("algo.cudagraphs"):  # a near-twin of the packed learner's own key: named
        assert "the packed learner's own: algo.cuda_graphs" in lines[0]
    assert not (tmp_path / "run").exists()
