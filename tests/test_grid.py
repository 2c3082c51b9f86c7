"""Issue 4: the experiment grids expand to exactly the experiment §8 runs; issue 12 item 6: each
job packs the seeds of its cell, and every member runs in the folder its solo run used."""

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from muscoord.config import CONF_DIR, ConfigError
from muscoord.grid import grid_jobs, grid_runs, job_folder, job_folders

ROOT = Path(__file__).resolve().parent.parent
CONTROLLERS = ["mc", "mo", "fi200", "fi300", "fi600", "fi900"]
SEEDS = ["0", "1", "2", "3", "4"]


def members(jobs):
    return {tuple(sorted(job)) for job in jobs}


def product(**axes):
    keys = sorted(axes)
    return {tuple(f"{k}={v}" for k, v in zip(keys, values))
            for values in itertools.product(*(axes[k] for k in keys))}


PACK5 = ["[0,1,2,3,4]"]
GRIDS = [
    ("monoped_grid", 120, dict(controller=CONTROLLERS, freq=["20", "10", "5", "3"],
                               obs=["nominal", "delayed", "partial", "delayed_partial", "substituted"],
                               seeds=PACK5)),
    ("biped_grid", 36, dict(controller=CONTROLLERS, freq=["10", "5", "3"], obs=["nominal", "substituted"],
                            seeds=PACK5)),
    ("smoke_grid", 4, dict(controller=["mc", "fi300"], freq=["20", "10"], obs=["nominal"], seeds=["[0,1]"])),
    ("mass_sensitivity", 12, {"controller": ["mc", "mo", "fi300", "fi900"],
                              "task.density": ["1000", "2000", "4500"], "seeds": PACK5}),
    ("mass_sensitivity_smoke", 12, {"controller": ["mc", "mo", "fi300", "fi900"],
                                    "task.density": ["1000", "2000", "4500"], "seeds": ["[0]"]}),
    ("budget_study", 18, {"controller": ["mc", "mo", "fi300"],
                          "cell": ["5hz_nominal", "5hz_delayed", "5hz_partial", "5hz_delayed_partial",
                                   "5hz_substituted", "3hz_substituted"], "seeds": PACK5}),
    ("budget_study_smoke", 4, {"controller": ["mc", "fi300"], "cell": ["5hz_nominal", "3hz_substituted"],
                               "seeds": ["[0,1]"]}),
    ("learner_check", 30, {"algo": ["sac", "sb3_sac"], "cell": ["mc_3hz_nominal", "fi300_3hz_nominal",
                                                                "mc_5hz_substituted"],
                           "seed": ["0", "1", "2", "3", "4"]}),
]
RUNS = {"monoped_grid": 600, "biped_grid": 180, "smoke_grid": 8, "mass_sensitivity": 60,
        "mass_sensitivity_smoke": 12, "budget_study": 90, "budget_study_smoke": 8, "learner_check": 30}


@pytest.mark.parametrize("experiment,size,axes", GRIDS)
def test_grid_sizes_and_members(experiment, size, axes):
    jobs = grid_jobs(experiment)
    assert len(jobs) == size
    assert members(jobs) == product(**axes)


def solo_jobs(runs):
    """Each run as the solo job of today: its job with seed=<s> instead of seeds=[...]."""
    return [[o for o in run.job if not o.startswith("seeds=")] + [f"seed={run.seed}"] for run in runs]


@pytest.mark.parametrize("experiment", [g[0] for g in GRIDS])
def test_every_member_runs_in_its_solo_folder(experiment):
    # the folders of the grid before packing: the report and the skip of finished runs find them
    runs = grid_runs(experiment, grid_jobs(experiment))
    assert len(runs) == RUNS[experiment] == len({r.folder for r in runs})
    assert [r.folder for r in runs] == job_folders(experiment, solo_jobs(runs))
    for run in runs:
        assert run.folder.name == f"seed{run.seed}"
        packed = any(o.startswith("seeds=") for o in run.job)  # the learner check trains one seed per job
        assert (run.pack is not None) == packed and (not packed or run.pack.parent == run.folder.parent)


def test_member_folders_spelled_out():
    runs = grid_runs("monoped_grid", grid_jobs("monoped_grid"))
    first = [r for r in runs if r.job == runs[0].job]
    assert [str(r.folder) for r in first] == [f"outputs/sweeps/monoped/nominal/20hz/mc/seed{s}" for s in range(5)]
    assert {str(r.pack) for r in first} == {"outputs/sweeps/monoped/nominal/20hz/mc/seeds0-1-2-3-4"}
    mass = grid_runs("mass_sensitivity", grid_jobs("mass_sensitivity"))
    assert Path("outputs/mass_sensitivity/monoped/nominal/3hz/fi900/density2000/seed3") in {r.folder for r in mass}
    # one member folder against a full Hydra composition of today's solo job
    run = [r for r in mass if r.seed == 3][-1]
    assert run.folder == _composed_folder("mass_sensitivity", solo_jobs([run])[0])


def test_command_line_overrides_replace_swept_values():
    # as Hydra's BasicSweeper: a value given on the command line replaces the swept one
    solo = grid_jobs("smoke_grid", ["seeds=null", "seed=0,1"])
    assert len(solo) == 8 and all("seeds=null" in job for job in solo)
    runs = grid_runs("smoke_grid", solo)
    assert {r.pack for r in runs} == {None}
    assert [r.folder for r in runs] == job_folders("smoke_grid", solo)
    two = grid_jobs("smoke_grid", ["seeds=[3,4]", "total_frames=300"])
    assert len(two) == 4 and all("seeds=[3,4]" in j and "total_frames=300" in j for j in two)
    assert {r.folder.name for r in grid_runs("smoke_grid", two)} == {"seed3", "seed4"}
    with pytest.raises(ConfigError, match="seed=3 given together"):
        grid_runs("smoke_grid", grid_jobs("smoke_grid", ["seed=3"]))


def test_every_smoke_job_has_its_own_folder():
    folders = job_folders("smoke_grid", grid_jobs("smoke_grid"))
    assert len(set(folders)) == 4
    assert folders[0] == Path("outputs/smoke/monoped/nominal/20hz/mc/seed0")  # Hydra's; the pack's: seeds0-1


def test_biped_grid_uses_the_biped():
    folder = job_folder("biped_grid", grid_jobs("biped_grid")[0])
    assert folder.parts[:3] == ("outputs", "sweeps", "biped")


def run_cli(args, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": str(ROOT)})


def test_grid_listing_cli(tmp_path):
    proc = run_cli(["runners.grid", "experiment=smoke_grid"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[-1] == "smoke_grid: 4 jobs (4 packs), 8 runs: 0 done, 0 partial, 8 pending"
    assert lines[0].split() == ["pending", "outputs/smoke/monoped/nominal/20hz/mc/seed0", "pack", "seeds0-1",
                                "controller=mc", "freq=20", "obs=nominal", "seeds=[0,1]"]
    assert lines[1].split()[:4] == ["pending", "outputs/smoke/monoped/nominal/20hz/mc/seed1", "pack", "seeds0-1"]
    # statuses read per member folder: one member done, the other partway
    cell = tmp_path / "outputs/smoke/monoped/nominal/20hz/mc"
    (cell / "seed1").mkdir(parents=True)
    (cell / "seed1/results.json").write_text("{}")
    (cell / "seed0").mkdir()
    (cell / "seed0/metrics.csv").write_text("frames,wall_time_s\n50,1.0\n150,2.0\n")
    proc = run_cli(["runners.grid", "experiment=smoke_grid"], tmp_path)
    lines = proc.stdout.splitlines()
    assert lines[0].split()[:3] == ["partial", "150", "outputs/smoke/monoped/nominal/20hz/mc/seed0"]
    assert lines[1].split()[:2] == ["done", "outputs/smoke/monoped/nominal/20hz/mc/seed1"]
    assert lines[-1] == "smoke_grid: 4 jobs (4 packs), 8 runs: 1 done, 1 partial, 6 pending"
    solo = run_cli(["runners.grid", "experiment=smoke_grid", "seeds=null", "seed=0,1", "--summary"], tmp_path)
    assert solo.stdout.strip() == "smoke_grid: 8 jobs (0 packs), 8 runs: 1 done, 1 partial, 6 pending"


def test_a_run_complete_at_a_smaller_budget_lists_as_partial_at_it(tmp_path):
    """A grid extended to a larger total_frames: a run whose results.json is at the smaller
    budget is not done (the launch extends it), it is partial at the budget it reached."""
    cell = tmp_path / "outputs/smoke/monoped/nominal/20hz/mc"
    for seed, frames in ((0, 400), (1, 200)):  # smoke_grid's total_frames is 400
        (cell / f"seed{seed}").mkdir(parents=True)
        (cell / f"seed{seed}/results.json").write_text(json.dumps({"total_frames": frames}))
    lines = run_cli(["runners.grid", "experiment=smoke_grid"], tmp_path).stdout.splitlines()
    assert lines[0].split()[:2] == ["done", "outputs/smoke/monoped/nominal/20hz/mc/seed0"]
    assert lines[1].split()[:3] == ["partial", "200", "outputs/smoke/monoped/nominal/20hz/mc/seed1"]
    longer = run_cli(["runners.grid", "experiment=smoke_grid", "total_frames=1000", "--summary"], tmp_path)
    assert longer.stdout.strip() == "smoke_grid: 4 jobs (4 packs), 8 runs: 0 done, 2 partial, 6 pending"


def test_grid_listing_cli_errors(tmp_path):
    both = run_cli(["runners.grid", "experiment=smoke_grid", "seed=3"], tmp_path)
    assert both.returncode == 2, both.stderr
    assert both.stderr.startswith("error: job #0 (controller=mc freq=20): seeds=[0, 1] and seed=3 given together")
    assert len(both.stderr.strip().splitlines()) == 1
    bad = run_cli(["runners.grid", "experiment=nope"], tmp_path)
    assert bad.returncode == 2 and "monoped_grid" in bad.stderr
    # what the launch would refuse (muscoord.sweep), in one line and no traceback
    seven = run_cli(["runners.grid", "experiment=smoke_grid", "freq=20,7", "--summary"], tmp_path)
    assert seven.returncode == 2 and seven.stderr.startswith("error: job #1 (controller=mc freq=7): freq 7 Hz"), seven.stderr
    option = run_cli(["runners.grid", "experiment=smoke_grid", "controller=xyz", "--summary"], tmp_path)
    assert option.returncode == 2, option.stderr[-2000:]
    assert option.stderr.strip().splitlines() == [
        "error: In 'config': Could not find 'controller/xyz'; allowed: fi, fi200, fi300, fi600, fi900, mc, mo"]


def test_mass_sensitivity_runs_are_3hz_nominal_and_apart():
    runs = [r for r in grid_runs("mass_sensitivity", grid_jobs("mass_sensitivity"))
            if r.seed == 0 and "controller=mc" in r.job]
    folders = [r.folder for r in runs]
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
    # a seeds list set by one job is taken back before the next (grid_runs reads it per job)
    runs = grid_runs("mass_sensitivity_smoke", [["controller=mc", "seeds=[5,6]"],
                                                ["controller=mc", "seeds=null", "seed=1"]])
    assert [(r.seed, r.pack is None) for r in runs] == [(5, False), (6, False), (1, True)]


# ---------------------------------------------------------------------------- a real packed grid
# The smoke grid trained for real, every member in its solo folder, and its rerun writing nothing:
# tests/test_quickstart.py, which runs docs/index.md's quick start (that grid, its listing, its report).


def test_study_cells_compose_to_their_frequency_condition_and_controller():
    """conf/cell/: a grid whose cells are no full product (the budget study, the learner check)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        budget = compose("config", overrides=["experiment=budget_study", "controller=mo", "cell=3hz_substituted"])
        check = compose("config", overrides=["experiment=learner_check", "cell=mc_5hz_substituted", "algo=sb3_sac"])
    assert (budget.freq, budget.obs.name, budget.controller.tag, budget.total_frames) == (3, "substituted", "mo", 300000)
    assert list(budget.eval.at_frames) == [25000, 50000, 100000, 200000, 300000]
    assert budget.algo.gamma == pytest.approx(1 - 0.5 / 3)
    assert (check.freq, check.obs.name, check.controller.tag, check.algo.name) == (5, "substituted", "mc", "sb3_sac")
    assert list(check.eval.at_frames) == [50000, 100000] and check.total_frames == 100000


def test_the_listing_reads_the_sweep_dir_of_the_command_line(tmp_path):
    """runners.grid experiment=... hydra.sweep.dir=D lists the runs in D, where the launch with
    the same hydra.sweep.dir put them."""
    proc = run_cli(["runners.grid", "experiment=smoke_grid", f"hydra.sweep.dir={tmp_path / 'mine'}"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0].split()[1] == f"{tmp_path / 'mine'}/monoped/nominal/20hz/mc/seed0"
