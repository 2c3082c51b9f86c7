"""The command line keeps the docs' promises (issue 29 items 2 and 5).

- A mistyped key (`total_frame=100`, `eval.interva=5`, `algo.lr_x=1`) is refused by
  runners.train in one line naming it and the closest key there is, exit code 2, before Hydra
  composes and before torch loads.
- The exit-code table of docs/training.md ("Exit codes"), row by row: each code the table
  lists comes out of `runners.train` for a case of that row (in-process, through Hydra's main,
  the run's own failure raised where the learners would raise it), and names the tests that
  reach the same code end to end. A row without a case here fails.
- `runners.grid` takes the launch's overrides, the launcher's (hydra/launcher=joblib
  hydra.launcher.n_jobs=4) included.
"""

from __future__ import annotations

import errno
import logging
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import runners.train as train_cli
from muscoord import train
from muscoord.config import ConfigError
from muscoord.rundir import TrainingError
from muscoord.runlock import FolderInUse
from muscoord.stopping import RunStopped
from test_run_lifecycle import QUICK, fake_run_folder

pytestmark = pytest.mark.filterwarnings(r"ignore:\s*'hydra/launcher/\w+' is validated against ConfigStore schema")

ROOT = Path(__file__).resolve().parent.parent


# ---------------------------------------------------------------------------- a mistyped key
@pytest.mark.parametrize("args,closest", [
    (["total_frame=100"], "total_frames"),
    (["eval.interva=5"], "eval.interval"),
    (["algo.lr_x=1"], "algo.lr"),
    (["checkpoint.intervall=100"], "checkpoint.interval"),
    (["controller=fi", "controller.stiffnes=450"], "controller.stiffness"),
    (["terrain=flat"], "task.terrain"),
    (["task.terrain.flatt=true"], "task.terrain.flat"),
    (["-m", "freq=20,10", "total_frame=3"], "total_frames"),  # a sweep's: one line, not one per job
    (["-m", "experiment=smoke_grid", "eval.interva=5"], "eval.interval"),
])
def test_a_mistyped_key_is_refused_in_one_line_naming_the_closest(args, closest, capsys):
    key = next(a for a in args if a.split("=")[0].split(".")[-1] not in ("controller", "experiment", "freq")
               and not a.startswith("-")).split("=")[0]
    with pytest.raises(SystemExit) as exit_:
        train_cli.refuse_unknown_keys(args)
    lines = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"error: {key}=") and f"no key {key} " in lines[0], lines[0]
    assert f"did you mean {closest}?" in lines[0], lines[0]


@pytest.mark.parametrize("args", [
    [], ["total_frames=100", "eval.interval=50", "algo.lr=0.001", "seed=3", "seeds=[0,1]"],
    ["task.terrain.flat=true", "task=biped", "task.density=900"],
    ["controller=fi", "controller.stiffness=450"], ["+brand_new_key=1"], ["~eval.at_frames"],
    ["-m", "controller=mc,fi", "controller.stiffness=450"],  # a swept group's keys: the sweeper's, per job
    ["-m", "experiment=smoke_grid", "controller.stiffness=450"],  # the experiment sweeps controller
    ["--cfg", "job", "hydra.run.dir=/tmp/x", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
    ["eval.at_frames=[100,200]", "cell=mc_5hz_substituted", "algo=sb3_sac"],
])
def test_keys_that_exist_pass(args, capsys):
    train_cli.refuse_unknown_keys(args)
    assert capsys.readouterr().err == ""


def test_a_value_has_no_keys_below_it():
    from hydra import compose, initialize_config_dir

    from muscoord.checks import unknown_key
    from muscoord.config import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config")
    assert unknown_key(cfg, "seed.x") == "seed is a value (0), not a group of keys: no key seed.x"
    assert unknown_key(cfg, "eval.at_frames.x") is None  # below a null: Hydra's to judge
    assert unknown_key(cfg, "task.terrain.flat") is None
    assert "eval has: interval, episodes" in unknown_key(cfg, "eval.qqqqqqqqqqqq")


def test_runners_train_total_frame_prints_one_line_and_exits_2(tmp_path):
    """Acceptance 3 of issue 29, as a user types it: one line, exit code 2, no folder, no torch."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "runners.train", "total_frame=100",
                           f"hydra.run.dir={tmp_path / 'run'}"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    lines = [line for line in proc.stderr.splitlines() if not line.startswith("import time:")]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
    assert lines[0] == ("error: total_frame=100: no key total_frame in the config; did you mean total_frames? "
                        "(+total_frame=100 adds it; python -m runners.train --cfg job lists every key)")
    imported = {line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}
    assert "omegaconf" in imported and not {"torch", "mujoco", "torchrl"} & imported
    assert not (tmp_path / "run").exists()


# ---------------------------------------------------------------------------- the exit-code table
def table_codes() -> list[str]:
    """The codes column of docs/training.md's exit-code table, a row each ('143 / 130 / 140')."""
    text = (ROOT / "docs" / "training.md").read_text()
    section = text[text.index("### Exit codes"):]
    rows = re.findall(r"^\| ([\d /]+?) \|", section[:section.index("\n\n", section.index("| code"))], re.M)
    assert rows, "docs/training.md lost its exit-code table"
    return rows


def raising(error):
    def run_one(cfg, run_dir, on_accept=None):
        raise error
    return run_one


def finished(cfg, run_dir, on_accept=None):
    return {"success_rate": 0.5, "normalized_return_mean": 0.25, "normalized_return_std": 0.125}


# code -> (cases: (name, extra overrides, folder to lay first or None, run_one replacement or None,
#          words of the one line[, the code of a row of several]), the tests that reach the code end to end)
ROWS = {
    "0": ([("finished", [], None, finished, "success 50%"),
           ("skipped, the folder holding the finished run", [], "finished", None, "success 50%")],
          ["test_run_lifecycle.py::test_each_logger_runs_to_the_end",
           "test_run_lifecycle.py::test_a_read_only_folder_is_skipped_when_finished_and_named_when_not"]),
    "1": ([("a NaN loss", [], None, raising(TrainingError("non-finite loss_qvalue at frame 400; kept frame 300")),
            "error: non-finite loss_qvalue"),
           ("a file not written", [], None, raising(OSError(errno.ENOSPC, "No space left on device")),
            "No space left on device")],
          ["test_training.py::test_nan_loss_stops_and_keeps_last_checkpoint",
           "test_pack.py::test_nan_in_one_member_stops_it_alone"]),
    "2": ([("a bad config value", ["freq=7"], None, None, "error: freq 7 Hz does not divide"),
           ("a mistyped key", ["total_frame=100"], None, None, "error: total_frame=100: no key total_frame"),
           ("a folder holding another config", ["algo.lr=0.001"], "unfinished", None,
            "holds a run with a different config"),
           ("any run, with resume=never", ["resume=never"], "unfinished", None, "resume=never"),
           ("a folder that is not writable", [], None,
            raising(ConfigError("run folder /x is not writable (Read-only file system)")), "is not writable")],
          ["test_training.py::test_a_bad_value_is_refused_before_torch_loads",
           "test_run_lifecycle.py::test_a_refused_resume_touches_nothing",
           "test_run_lifecycle.py::test_a_read_only_folder_is_skipped_when_finished_and_named_when_not"]),
    "3": ([("the folder in use", [], None,
            raising(FolderInUse("run folder /x is in use by another process (host h, pid 1, since t)")), "in use")],
          ["test_run_lifecycle.py::test_a_second_process_is_refused_while_the_holder_lives"]),
    "143 / 130 / 140": ([(name, [], None, raising(RunStopped(f"stopped by {name} at frame 750", int(sig))),
                          f"stopped: stopped by {name} at frame 750", 128 + int(sig))
                         for name, sig in [("SIGTERM", signal.SIGTERM), ("SIGINT", signal.SIGINT),
                                           ("SIGUSR2", signal.SIGUSR2)]],
                        ["test_run_lifecycle.py::test_a_signal_checkpoints_and_the_rerun_resumes_there",
                         "test_run_lifecycle.py::test_a_signal_is_handed_on_to_the_previous_handler"]),
}
CASES = [(code, case) for code, (cases, _) in ROWS.items() for case in cases]


def test_every_row_of_the_table_has_its_cases():
    assert table_codes() == list(ROWS), "a row of docs/training.md's exit codes without a case here, or the reverse"
    for code, (_, tests) in ROWS.items():
        for name in tests:  # the end-to-end tests of each row are still there
            file, function = name.split("::")
            assert f"def {function}(" in (ROOT / "tests" / file).read_text(), f"row {code}: {name} is gone"


@pytest.fixture
def root_logging():
    """The root logger as it was: Hydra's main points it at the (captured) stdout of the test."""
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for handler in [h for h in root.handlers if h not in handlers]:
        root.removeHandler(handler)
    root.setLevel(level)


@pytest.mark.parametrize("code,case", CASES, ids=[f"{code}-{case[0]}" for code, case in CASES])
def test_an_exit_code_of_the_table(code, case, tmp_path, monkeypatch, capsys, root_logging):
    """runners.train as `python -m runners.train` runs it (its checks before Hydra, then
    Hydra's main), with the run's outcome replaced where the case says so."""
    name, extra, folder, run_one, words, *signalled = case
    run = tmp_path / "run"
    if folder is not None:
        fake_run_folder(run, *QUICK, finished=folder == "finished")
    if run_one is not None:
        monkeypatch.setattr(train, "run_one", run_one)
    monkeypatch.setattr(train_cli, "torch_threads", lambda launcher: __import__("torch").get_num_threads())
    argv = [*QUICK, *extra, f"hydra.run.dir={run}"]
    monkeypatch.setattr(sys, "argv", ["runners/train.py", *argv])
    got = 0
    try:
        train_cli.refuse_legacy_keys(argv)
        train_cli.refuse_unknown_options(argv)
        train_cli.refuse_unknown_keys(argv)
        train_cli.register_sweeper()
        train_cli.main()
    except SystemExit as exit_:
        got = exit_.code or 0
    out = capsys.readouterr()
    assert got == (signalled[0] if signalled else int(code)), f"{name}: exit {got}\n{out.err[-2000:]}"
    if got == 0:
        assert words in out.out, out.out
    else:
        lines = [line for line in out.err.splitlines() if line.startswith(("error:", "stopped:"))]
        assert len(lines) == 1 and words in lines[0], out.err[-2000:]


# ---------------------------------------------------------------------------- runners.grid
@pytest.mark.parametrize("launcher", [["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
                                      ["hydra/launcher=submitit_slurm", "hydra.launcher.partition=cpu"]])
def test_the_grid_listing_takes_the_launchers_overrides(launcher, tmp_path, monkeypatch, capsys):
    from runners import grid

    monkeypatch.chdir(tmp_path)
    grid.main(["experiment=smoke_grid", *launcher, "--summary"])
    assert capsys.readouterr().out.strip() == "smoke_grid: 4 jobs (4 packs), 8 runs: 0 done, 0 partial, 8 pending"


def test_a_launchers_option_without_its_launcher_is_named(tmp_path, monkeypatch, capsys):
    from runners import grid

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        grid.main(["experiment=smoke_grid", "hydra.launcher.n_jobs=2", "--summary"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(lines) == 1 and "hydra/launcher=joblib" in lines[0], lines
