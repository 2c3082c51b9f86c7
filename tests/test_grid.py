"""Issue 4: the experiment grids expand to exactly the SPEC §8 runs."""

import itertools
import subprocess
import sys
from pathlib import Path

import pytest

from muscoord.grid import grid_jobs, job_folder, job_folders

ROOT = Path(__file__).resolve().parent.parent
CONTROLLERS = ["mc", "mo", "fi200", "fi300", "fi600", "fi900"]
SEEDS = ["0", "1", "2", "3", "4"]


def members(jobs):
    return {tuple(sorted(job)) for job in jobs}


def product(**axes):
    keys = sorted(axes)
    return {tuple(f"{k}={v}" for k, v in zip(keys, values))
            for values in itertools.product(*(axes[k] for k in keys))}


@pytest.mark.parametrize(
    "experiment,size,axes",
    [
        ("monoped_grid", 600, dict(controller=CONTROLLERS, freq=["20", "10", "5", "3"],
                                   obs=["nominal", "delayed", "partial", "delayed_partial", "substituted"],
                                   seed=SEEDS)),
        ("biped_grid", 180, dict(controller=CONTROLLERS, freq=["10", "5", "3"],
                                 obs=["nominal", "substituted"], seed=SEEDS)),
        ("smoke_grid", 8, dict(controller=["mc", "fi300"], freq=["20", "10"], obs=["nominal"],
                               seed=["0", "1"])),
        ("mass_sensitivity", 60, {"controller": ["mc", "mo", "fi300", "fi900"],
                                  "task.density": ["1000", "2000", "4500"], "seed": SEEDS}),
        ("mass_sensitivity_smoke", 12, {"controller": ["mc", "mo", "fi300", "fi900"],
                                        "task.density": ["1000", "2000", "4500"], "seed": ["0"]}),
    ],
)
def test_grid_sizes_and_members(experiment, size, axes):
    jobs = grid_jobs(experiment)
    assert len(jobs) == size
    assert members(jobs) == product(**axes)


def test_every_smoke_job_has_its_own_folder():
    folders = job_folders("smoke_grid", grid_jobs("smoke_grid"))
    assert len(set(folders)) == 8
    assert folders[0] == Path("outputs/smoke/monoped/nominal/20hz/mc/seed0")


def test_biped_grid_uses_the_biped():
    folder = job_folder("biped_grid", grid_jobs("biped_grid")[0])
    assert folder.parts[:3] == ("outputs", "sweeps", "biped")


def test_grid_listing_cli():
    proc = subprocess.run([sys.executable, "-m", "runners.grid", "experiment=smoke_grid", "--summary"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "smoke_grid: 8 jobs" in proc.stdout
    bad = subprocess.run([sys.executable, "-m", "runners.grid", "experiment=nope"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "monoped_grid" in bad.stderr


def test_mass_sensitivity_runs_are_3hz_nominal_and_apart():
    jobs = [j for j in grid_jobs("mass_sensitivity") if "seed=0" in j and "controller=mc" in j]
    folders = job_folders("mass_sensitivity", jobs)
    assert len(set(folders)) == 3
    assert all("3hz" in f.parts and "nominal" in f.parts for f in folders)
    assert {f.parts[-2] for f in folders} == {"density1000", "density2000", "density4500"}


def _composed_folder(experiment, job):
    """The folder of one job from its own full Hydra composition (the reference)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf, open_dict

    from muscoord.config import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[f"experiment={experiment}", *job], return_hydra_config=True)
    sweep = OmegaConf.to_container(cfg.hydra.sweep, resolve=False)
    with open_dict(cfg):
        del cfg["hydra"]
        cfg["_sweep"] = sweep
    return Path(str(cfg._sweep.dir)) / str(cfg._sweep.subdir)


def test_job_folders_equal_one_composition_per_job():
    # job_folders composes once per set of group choices and applies values on top; a
    # value set by one job (task.density, controller.stiffness) must not leak into the next
    jobs = [
        *grid_jobs("mass_sensitivity_smoke")[:4],
        ["controller=mc", "seed=1"],
        ["controller=fi300", "controller.stiffness=450", "seed=2"],
        ["controller=fi300", "seed=2"],
        ["controller=mc", "task.density=2000", "freq=10", "obs=partial"],
        ["controller=mc", "freq=10", "obs=partial"],
        ["controller=mc", "hydra.sweep.dir=elsewhere", "seed=3"],
        ["+task.extra=1", "controller=mo"],
    ]
    expected = [_composed_folder("mass_sensitivity_smoke", job) for job in jobs]
    assert job_folders("mass_sensitivity_smoke", jobs) == expected
    assert len(set(expected)) == len(expected)  # every job its own folder: each override counts
