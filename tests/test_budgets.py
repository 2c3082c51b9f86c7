"""Full evaluations at chosen budgets (eval.at_frames) and runs extended to a larger budget
(issue 19): for a solo run, a pack and algo=sb3_sac."""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from muscoord import train
from muscoord.config import ConfigError
from test_training import cfg_of

SMALL = ["logger=none", "progress=false", "freq=20", "algo.hidden=[32,32]", "algo.batch_size=32",
         "algo.warmup_frames=100", "eval.interval=100", "eval.episodes=2", "eval.final_episodes=3",
         "checkpoint.interval=100", "metrics_interval=50"]
LEARNERS = {"sac": [], "sb3_sac": ["algo=sb3_sac"]}
CLOCK = ("wall_time_s", "fps", "provenance")  # what may differ between two runs of the same numbers


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def rows(run: Path) -> list[dict]:
    with open(run / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k not in CLOCK} for r in csv.DictReader(f)]


def results(path: Path) -> dict:
    return {k: v for k, v in json.loads(path.read_text()).items() if k not in CLOCK}


def run(tmp_path, name, *overrides, algo="sac", seeds=None):
    cfg = cfg_of(*SMALL, *LEARNERS[algo], *overrides)
    if seeds is None:
        return train.run_one(cfg, tmp_path / name)
    return train.run(cfg, [tmp_path / name / f"seed{s}" for s in seeds], seeds)


@pytest.mark.parametrize("algo", list(LEARNERS))
def test_budgets_are_full_evaluations_and_leave_training_as_it_was(tmp_path, algo):
    plain = run(tmp_path, "plain", "total_frames=300", algo=algo)
    # 170: a frame with no metrics row, evaluation or checkpoint due (metrics_interval 50)
    budgeted = run(tmp_path, "budgeted", "total_frames=300", "eval.at_frames=[150,170,200,300,5000]", algo=algo)
    assert rows(tmp_path / "plain") == rows(tmp_path / "budgeted")  # the same training, number for number
    assert {k: v for k, v in plain.items() if k not in CLOCK} == {k: v for k, v in budgeted.items() if k not in CLOCK}
    at = tmp_path / "budgeted" / "results_at"
    assert sorted(p.name for p in at.iterdir()) == ["150.episodes.csv", "150.json", "170.episodes.csv", "170.json",
                                                     "200.episodes.csv", "200.json",
                                                     "300.episodes.csv", "300.json"]  # 5000: not reached
    assert json.loads((at / "170.json").read_text())["total_frames"] == 170
    # the one at total_frames is results.json, its episodes episodes.csv
    assert json.loads((at / "300.json").read_text()) == json.loads((tmp_path / "budgeted" / "results.json").read_text())
    assert (at / "300.episodes.csv").read_text() == (tmp_path / "budgeted" / "episodes.csv").read_text()
    early = json.loads((at / "150.json").read_text())
    assert early["total_frames"] == 150 and early["episodes"] == 3 and "stochastic_success_rate" in early
    assert (tmp_path / "plain" / "results_at" / "300.json").exists()  # every run keeps its final budget


def test_an_extended_run_equals_the_straight_run(tmp_path):
    """1000 frames, then extended to 1500, is the straight 1500-frame run with eval.at_frames=[1000,1500]
    (2000 -> 3000 passes the same, in 2.5 min on a 2-core EPYC: too long for every CI run):
    the final checkpoint holds the env mid-episode, the learner, its buffer and its streams."""
    first = run(tmp_path, "extended", "total_frames=1000")
    assert first["total_frames"] == 1000
    kept = results(tmp_path / "extended" / "results.json")
    again = run(tmp_path, "extended", "total_frames=1500")
    straight = run(tmp_path, "straight", "total_frames=1500", "eval.at_frames=[1000,1500]")
    ext, st = tmp_path / "extended", tmp_path / "straight"
    assert rows(ext) == rows(st) and [int(r["frames"]) for r in rows(ext)][-1] == 1500
    assert results(ext / "results_at" / "1000.json") == results(st / "results_at" / "1000.json") == kept
    assert results(ext / "results.json") == results(st / "results.json") == {
        k: v for k, v in again.items() if k not in CLOCK} == {k: v for k, v in straight.items() if k not in CLOCK}
    assert results(ext / "results_at" / "1500.json") == results(ext / "results.json")
    assert "extending" in (ext / "train.log").read_text()


def test_a_pack_extends_member_by_member(tmp_path):
    run(tmp_path, "extended", "total_frames=600", seeds=[0, 1])
    run(tmp_path, "extended", "total_frames=900", seeds=[0, 1])
    run(tmp_path, "straight", "total_frames=900", "eval.at_frames=[600]", seeds=[0, 1])
    for seed in (0, 1):
        ext, st = tmp_path / "extended" / f"seed{seed}", tmp_path / "straight" / f"seed{seed}"
        assert rows(ext) == rows(st)
        for name in ("results_at/600.json", "results_at/900.json", "results.json"):
            assert results(ext / name) == results(st / name), (seed, name)


def test_sb3_extends_from_its_final_checkpoint(tmp_path):
    """SB3 restarts its env when it goes on (a new episode), so an extended SB3 run is not the
    straight run bit for bit; it goes on from its checkpoint and keeps what it measured."""
    first = run(tmp_path, "run", "total_frames=300", algo="sb3_sac")
    before = rows(tmp_path / "run")
    second = run(tmp_path, "run", "total_frames=450", algo="sb3_sac")
    assert second["total_frames"] == 450 and second["algo"] == "sb3_sac"
    after = rows(tmp_path / "run")
    assert after[:len(before)] == before and [int(r["frames"]) for r in after[len(before):]] == [350, 400, 450]
    assert results(tmp_path / "run" / "results_at" / "300.json") == {k: v for k, v in first.items() if k not in CLOCK}
    assert json.loads((tmp_path / "run" / "results.json").read_text())["total_frames"] == 450


def snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in sorted(folder.rglob("*"))}


@pytest.mark.parametrize("algo", list(LEARNERS))
@pytest.mark.parametrize("finished", [True, False])
def test_a_lower_budget_is_refused_in_one_line_touching_nothing(tmp_path, algo, finished):
    run(tmp_path, "run", "total_frames=300", algo=algo)
    folder = tmp_path / "run"
    if not finished:  # killed in its final evaluation: the checkpoint at 300, no results.json
        (folder / "results.json").unlink()
    before = snapshot(folder)
    where = "results.json" if finished else "checkpoint.pt"
    with pytest.raises(ConfigError) as err:
        run(tmp_path, "run", "total_frames=200", algo=algo)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"total_frames=200 is below the 300 frames {folder} has trained ({where})"), message
    assert "total_frames>=300" in message
    assert snapshot(folder) == before


def test_a_pack_member_with_a_lower_budget_refuses_the_pack(tmp_path):
    run(tmp_path, "pack", "total_frames=300", seeds=[0, 1])
    before = snapshot(tmp_path / "pack")
    with pytest.raises(ConfigError, match=r"pack of seeds \[0, 1\] refused.*seed 0: total_frames=200 is below"):
        run(tmp_path, "pack", "total_frames=200", seeds=[0, 1])
    assert snapshot(tmp_path / "pack") == before


def test_a_run_of_an_older_version_extends_keeping_its_results(tmp_path):
    """A finished run written before results_at/ existed: its results.json and episodes.csv
    move to results_at/<frames>.* when it is extended."""
    run(tmp_path, "old", "total_frames=300")
    folder = tmp_path / "old"
    shutil.rmtree(folder / "results_at")
    kept = (folder / "results.json").read_text()
    run(tmp_path, "old", "total_frames=400")
    assert (folder / "results_at" / "300.json").read_text() == kept
    assert (folder / "results_at" / "300.episodes.csv").exists()
    assert json.loads((folder / "results.json").read_text())["total_frames"] == 400


@pytest.mark.parametrize("bad", [["eval.at_frames=5000"], ["eval.at_frames=[100,-5]"], ["eval.at_frames=[1.5]"],
                                 ["eval.at_frames=[150]", "frames_per_batch=20"]])  # 150 inside a block of 20
def test_bad_budgets_are_named(tmp_path, bad):
    with pytest.raises(ConfigError, match="eval.at_frames"):
        run(tmp_path, "run", "total_frames=300", *bad)
    assert not (tmp_path / "run").exists()
    assert os.listdir(tmp_path) == []


def test_the_smoke_budget_study_under_joblib_and_its_report(tmp_path):
    """`experiment=budget_study_smoke` (4 packs of 2, full evaluations at 200, 300, 400 frames)
    under joblib, then runners.report: its budgets_at page, figure and settled flags."""
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    sweep = tmp_path / "study"
    proc = subprocess.run([sys.executable, "-m", "runners.train", "-m", "experiment=budget_study_smoke",
                           "hydra/launcher=joblib", f"hydra.sweep.dir={sweep}", "eval.final_stochastic=false"],
                          cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    members = sorted(sweep.glob("monoped/*/*hz/*/seed*/results_at"))
    assert len(members) == 8 and all(sorted(p.name for p in m.glob("*.json")) == ["200.json", "300.json", "400.json"]
                                     for m in members)
    report = subprocess.run([sys.executable, "-m", "runners.report", str(sweep)], cwd=root, env=env,
                            capture_output=True, text=True, timeout=600)
    assert report.returncode == 0, report.stderr[-3000:]
    page = (sweep / "report" / "budgets_at.md").read_text()
    assert "**Settled**" in page and "| 3 Hz substituted | MC |" in page and "| 5 Hz nominal | FI300 |" in page
    assert (sweep / "report" / "budgets_at.png").stat().st_size > 10_000
    with open(sweep / "report" / "budgets_at.csv") as f:
        budgets = {int(r["frames"]) for r in csv.DictReader(f)}
    assert budgets == {200, 300, 400}


def test_a_run_saved_before_algo_cuda_graphs_existed_goes_on(tmp_path):
    """A key that only says how the update is launched (algo.cuda_graphs, added after runs were
    started) does not refuse a folder whose config.yaml lacks it."""
    from omegaconf import OmegaConf

    run(tmp_path, "old", "total_frames=200")
    saved = OmegaConf.load(tmp_path / "old" / "config.yaml")
    del saved.algo["cuda_graphs"]
    OmegaConf.save(saved, tmp_path / "old" / "config.yaml")
    out = run(tmp_path, "old", "total_frames=300")
    assert out["total_frames"] == 300
