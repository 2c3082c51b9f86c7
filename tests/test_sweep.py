"""A multirun's jobs are checked together before the first starts (muscoord/sweep.py, the
sweeper hydra_plugins/muscoord_sweeper of conf/config.yaml)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from muscoord.config import CONF_DIR
from muscoord.grid import grid_jobs
from muscoord.sweep import refusals

ROOT = Path(__file__).resolve().parent.parent
TINY = ["logger=none", "progress=false", "total_frames=300", "algo.hidden=[32,32]", "algo.batch_size=32",
        "algo.warmup_frames=100", "frames_per_batch=50", "eval.episodes=2", "eval.final_episodes=2"]


def refused(jobs, experiment=None, swept=None):
    """refusals() of these jobs, each composed as Hydra composes a sweep's job."""
    head = [] if experiment is None else [f"experiment={experiment}"]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return refusals(jobs, lambda job: compose("config", overrides=[*head, *job], return_hydra_config=True), swept)


@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_a_sweep_with_one_bad_job_is_refused_before_any_job_starts(tmp_path, launcher):
    """freq=20,7: the 20 Hz job used to train to its end before freq=7 was refused (basic),
    or to stop midway when the refused job ended the sweep (joblib)."""
    sweep = tmp_path / "sweep"
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "runners.train", "-m", *TINY, "freq=20,7",
                           f"hydra/launcher={launcher}", f"hydra.sweep.dir={sweep}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr[-3000:]
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 2, proc.stderr[-3000:]
    assert errors[0].startswith("error: job #1 (freq=7): freq 7 Hz does not divide the 600 Hz"), errors
    assert "refused before any of its 2 jobs started (1 refused" in errors[1], errors
    assert "Traceback" not in proc.stderr
    imported = {line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}
    assert not {"torch", "mujoco", "torchrl"} & imported
    assert not sweep.exists()  # not even Hydra's multirun.yaml


def test_every_refused_job_gets_its_own_line_numbered_as_hydra_launches():
    lines = refused([["freq=20"], ["freq=7"], ["freq=10"], ["freq=9"]], swept={"freq"})
    assert [line.split(":")[0] for line in lines] == ["job #1 (freq=7)", "job #3 (freq=9)"]


def test_only_the_swept_overrides_label_a_job():
    (line,) = refused([["task=biped", "obs=delayed", "seed=2"]], swept={"obs"})
    assert line.startswith("job #0 (obs=delayed): observation condition 'delayed' is not defined for the biped"), line


def test_an_unknown_group_option_names_the_allowed_ones():
    (line,) = refused([["controller=mc"], ["controller=xyz"]], swept={"controller"})
    assert line.startswith("job #1 (controller=xyz): "), line
    assert "Could not find 'controller/xyz'; allowed: fi, fi200, fi300, fi600, fi900, mc, mo" in line


def test_jobs_that_would_share_a_run_folder_are_refused(tmp_path):
    """hydra.sweep.subdir names no density: both jobs would write .../mc/seed0; and two packs
    sharing seed 1 would share its member folder."""
    base = [f"hydra.sweep.dir={tmp_path}"]
    (line,) = refused([[*base, "task.density=900"], [*base, "task.density=1100"]])
    assert f"its run folder {tmp_path}/monoped/nominal/5hz/mc/seed0 is job #0's too" in line
    (line,) = refused([[*base, "seeds=[0,1]"], [*base, "seeds=[1,2]"]], swept={"seeds"})
    assert line.startswith("job #1 (seeds=[1,2]): its run folder") and "/mc/seed1 is job #0's too" in line, line
    assert refused([[*base, "seeds=[0,1]"], [*base, "seeds=[2,3]"]]) == []


def test_a_device_is_checked_by_name_only_as_jobs_may_run_elsewhere():
    """device=cuda from a login node without a GPU, for Slurm nodes with one: not refused here
    (each job checks its own machine); a name that is no device at all is."""
    assert refused([["device=cuda", "seed=0"], ["device=cuda:1", "seed=1"]]) == []
    (line,) = refused([["device=tpu"]])
    assert "unknown device 'tpu'; allowed: auto, cpu, cuda, cuda:<index>" in line


@pytest.mark.parametrize("experiment", ["smoke_grid", "budget_study_smoke", "mass_sensitivity_smoke", "learner_check"])
def test_every_job_of_the_shipped_experiments_may_start(experiment):
    jobs = grid_jobs(experiment)
    assert jobs and refused(jobs, experiment) == []
