"""A run's life at grid scale (issue 13): loggers to the end, one process per folder,
signals, bad seeds, nothing touched on refusal, torn metrics rows, read-only folders."""

import csv
import json
import logging
import os
import re
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from contextlib import ExitStack

from muscoord import checks, loggers, rundir, train
from muscoord.config import ConfigError
from muscoord.metrics import MetricsFile
from muscoord.runlock import FolderInUse, RunLock
from muscoord.stopping import RunStopped
from test_training import TINY, cfg_of, read_frames, run_cli

ROOT = Path(__file__).resolve().parent.parent
# smaller still: fewer gradient steps and a short final evaluation
QUICK = [*TINY, "algo.utd_ratio=0.2", "eval.final_episodes=1", "eval.final_stochastic=false"]
WITH_LOGGER = [o for o in QUICK if o != "logger=none"]


def last_line(proc) -> str:
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    return lines[-1] if lines else ""


def snapshot(folder: Path) -> dict:
    """Every path under folder (itself included): its bytes (files) and mtime in ns."""
    out = {".": (None, folder.stat().st_mtime_ns)}
    for p in sorted(folder.rglob("*")):
        out[str(p.relative_to(folder))] = (p.read_bytes() if p.is_file() else None, p.stat().st_mtime_ns)
    return out


def fake_run_folder(folder: Path, *overrides, finished: bool) -> None:
    """A run folder as training leaves it, written by hand (no training needed)."""
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(OmegaConf.to_yaml(cfg_of(*overrides), resolve=True))
    (folder / "metrics.csv").write_text("frames,wall_time_s\n50,1.0\n100,2.0\n")
    (folder / "checkpoint.pt").write_bytes(b"not read by a refusal")
    (folder / "train.log").write_text("2026-01-01 00:00:00,000 INFO resuming\n")
    (folder / ".hydra").mkdir()
    (folder / ".hydra" / "overrides.yaml").write_text("- seed=0\n")
    if finished:
        (folder / "results.json").write_text(json.dumps(
            {"success_rate": 0.5, "normalized_return_mean": 0.25, "normalized_return_std": 0.125}))
    old = time.time() - 3600  # an hour old: a rewrite would show in the mtimes
    for p in [*folder.rglob("*"), folder]:
        os.utime(p, (old, old))


# ---------------------------------------------------------------------------- loggers
@pytest.mark.parametrize("name", ["csv", "wandb", "tensorboard", "none"])
def test_each_logger_runs_to_the_end(tmp_path, name):
    run = tmp_path / "run"
    proc = run_cli(*WITH_LOGGER, f"logger={name}", "total_frames=150", f"hydra.run.dir={run}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads((run / "results.json").read_text())
    assert results["total_frames"] == 150
    assert (run / ".hydra" / "overrides.yaml").exists()  # Hydra's copy, written by runners.train
    exp = "monoped-nominal-20hz-mc-s0"
    if name == "csv":  # TorchRL's CSV logs, closed at the end: the final scalars are there
        rows = (run / "csv" / exp / "scalars" / "final" / "success_rate.csv").read_text().splitlines()
        assert rows == [f"150,{results['success_rate']}"]
        assert len((run / "csv" / exp / "scalars" / "fps.csv").read_text().splitlines()) == 3
    elif name == "wandb":
        runs = list((run / "wandb").glob("offline-run-*/*.wandb"))
        assert len(runs) == 1 and exp in runs[0].name and runs[0].stat().st_size > 0
    elif name == "tensorboard":
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

        events = list((run / "tensorboard" / exp).glob("events.out.tfevents.*"))
        assert len(events) == 1
        acc = EventAccumulator(str(events[0]))
        acc.Reload()
        (final,) = acc.Scalars("final/success_rate")
        assert final.step == 150 and final.value == pytest.approx(results["success_rate"])
    for other in {"csv", "wandb", "tensorboard"} - {name}:
        assert not (run / other).exists(), other


def test_missing_tensorboard_is_named(monkeypatch):
    monkeypatch.setattr(loggers.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ConfigError, match="pip install tensorboard"):
        checks.validate(cfg_of(*TINY, "logger=tensorboard"))


def test_joblib_multirun_with_csv_finishes_and_its_rerun_does_nothing(tmp_path):
    sweep = tmp_path / "sweep"
    args = ["-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", *WITH_LOGGER, "logger=csv",
            "total_frames=150", "seed=0,1", f"hydra.sweep.dir={sweep}"]
    first = run_cli(*args, timeout=400)
    assert first.returncode == 0, first.stderr[-3000:]
    runs = [sweep / f"monoped/nominal/20hz/mc/seed{s}" for s in (0, 1)]
    for run in runs:
        assert (run / "results.json").exists()
        assert (run / "csv" / f"monoped-nominal-20hz-mc-s{run.name[-1]}" / "scalars" / "final").is_dir()
    before = [snapshot(run) for run in runs]
    again = run_cli(*args, timeout=400)
    assert again.returncode == 0, again.stderr[-3000:]
    assert [snapshot(run) for run in runs] == before  # every folder skipped: no file touched


# ---------------------------------------------------------------------------- the folder lock
HOLD = ("import sys, time\nfrom muscoord.runlock import RunLock\n"
        "RunLock(sys.argv[1]).acquire()\nprint('held', flush=True)\ntime.sleep(120)\n")


@contextmanager
def holder(folder: Path):
    """A real process holding folder's lock."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        yield proc
    finally:
        proc.kill()
        proc.wait()


def test_a_second_process_is_refused_while_the_holder_lives(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    with holder(run) as proc:
        before = snapshot(run)
        refused = run_cli(*QUICK, f"hydra.run.dir={run}", timeout=120)
        assert refused.returncode == 3, refused.stderr[-2000:]
        line = last_line(refused)
        assert line.startswith("error: ") and "in use" in line and "Traceback" not in refused.stderr
        assert f"host {socket.gethostname()}, pid {proc.pid}, since 20" in line, line
        assert snapshot(run) == before  # nothing written, nothing removed
        with pytest.raises(FolderInUse, match=f"pid {proc.pid}"):
            RunLock(run).acquire()  # and in this process too


def test_a_lock_left_by_a_dead_process_is_taken_over(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    with holder(run) as proc:
        dead = proc.pid
        proc.kill()  # kill -9: the kernel drops the flock, the file keeps host and pid
        proc.wait()
    result = train.run_one(cfg_of(*QUICK, "total_frames=150"), run)
    assert result["total_frames"] == 150
    log = (run / "train.log").read_text()
    assert f"took over the lock left by a process that is gone (host {socket.gethostname()}, pid {dead}," in log
    assert (run / "run.lock").read_text() == ""  # released cleanly at the end


# ---------------------------------------------------------------------------- signals
@pytest.mark.parametrize("sig,torn", [(signal.SIGTERM, "450,12.5,3"), (signal.SIGINT, "4x0" + ",1" * 20)],
                         ids=["SIGTERM", "SIGINT"])
def test_a_signal_checkpoints_and_the_rerun_resumes_there(tmp_path, sig, torn):
    run = tmp_path / "run"
    args = [*QUICK, "total_frames=400", "checkpoint.interval=10000", f"hydra.run.dir={run}"]
    proc = subprocess.Popen([sys.executable, "-m", "runners.train", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if (run / "metrics.csv").exists() and len(read_frames(run / "metrics.csv")) >= 3:
            break
        time.sleep(0.1)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err[-2000:]
    name = signal.Signals(sig).name
    frames = read_frames(run / "metrics.csv")
    stopped_at = frames[-1]
    assert stopped_at < 400 and not (run / "results.json").exists(), "stopped too late to test resume"
    assert torch.load(run / "checkpoint.pt", weights_only=False)["frames"] == stopped_at
    assert f"stopped by {name} at frame {stopped_at}" in err.strip().splitlines()[-1]
    log = (run / "train.log").read_text()
    assert f"received {name}" in log and f"stopped by {name} at frame {stopped_at}" in log

    with (run / "metrics.csv").open("a") as f:  # and a kill while the next row was written
        f.write(torn)
    again = run_cli(*args)
    assert again.returncode == 0, again.stderr[-2000:]
    log = (run / "train.log").read_text()
    assert f"resuming {run} from frame {stopped_at}" in log
    assert "dropped 1 line(s) that are not whole rows" in log
    assert read_frames(run / "metrics.csv") == list(range(50, 401, 50))


def test_a_signal_is_handed_on_to_the_previous_handler(tmp_path, monkeypatch):
    """submitit's requeue handler (SIGUSR2) is called once the checkpoint is written, and the
    handlers found before the run are back after it (launchers reuse processes)."""
    run = tmp_path / "run"
    seen = []

    def previous(signum, frame):
        seen.append((signum, torch.load(run / "checkpoint.pt", weights_only=False)["frames"],
                     read_frames(run / "metrics.csv")[-1]))

    from muscoord.packed_sac import PackedSAC

    real, calls = PackedSAC.update, {"n": 0}

    def update(self, batch):
        calls["n"] += 1
        if calls["n"] == 15:  # in the block that ends at frame 200 (10 updates a block after frame 100)
            os.kill(os.getpid(), signal.SIGUSR2)
        return real(self, batch)

    monkeypatch.setattr(PackedSAC, "update", update)
    old_usr2, old_term = signal.signal(signal.SIGUSR2, previous), signal.getsignal(signal.SIGTERM)
    try:
        with pytest.raises(RunStopped, match="stopped by SIGUSR2 at frame 200") as stopped:
            train.run_one(cfg_of(*QUICK, "total_frames=250", "checkpoint.interval=10000"), run)
        assert stopped.value.exit_code == 140
        assert seen == [(signal.SIGUSR2, 200, 200)]
        assert signal.getsignal(signal.SIGUSR2) is previous and signal.getsignal(signal.SIGTERM) is old_term
    finally:
        signal.signal(signal.SIGUSR2, old_usr2)


# ---------------------------------------------------------------------------- bad seeds
@pytest.mark.parametrize("seed,shown", [("-1", "-1 (int)"), ("abc", "'abc' (str)"), ("1.5", "1.5 (float)"),
                                        ("true", "True (bool)")])
def test_a_bad_seed_is_a_config_error_before_any_folder(tmp_path, seed, shown):
    with pytest.raises(ConfigError, match=re.escape(f"seed must be a whole number from 0 to 2**31 - 1, got {shown}")):
        train.run_one(cfg_of(*TINY, f"seed={seed}"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


# ---------------------------------------------------------------------------- refusals touch nothing
def test_a_refused_resume_touches_nothing(tmp_path):
    run = tmp_path / "run"
    fake_run_folder(run, *QUICK, finished=False)
    before = snapshot(run)
    proc = run_cli(*QUICK, "algo.lr=0.001", f"hydra.run.dir={run}", timeout=120)
    assert proc.returncode == 2 and "algo.lr" in last_line(proc), proc.stderr[-2000:]
    assert last_line(proc).startswith("error: ") and "Traceback" not in proc.stderr
    assert snapshot(run) == before


def test_a_config_rejected_after_the_checks_leaves_no_folder(tmp_path, monkeypatch):
    """A ConfigError from inside the run (here: the env build) removes the folder it made."""
    def no_env(*args, **kwargs):
        raise ConfigError("no such body")

    from muscoord.learners import packed as pack

    monkeypatch.setattr(pack, "build_env", no_env)
    with pytest.raises(ConfigError, match="no such body"):
        train.run_one(cfg_of(*TINY), tmp_path / "run")
    assert not (tmp_path / "run").exists()
    # a folder that held a run keeps it
    fake_run_folder(tmp_path / "old", *TINY, finished=False)
    before = snapshot(tmp_path / "old")
    with pytest.raises(ConfigError, match="no such body"):
        train.run_one(cfg_of(*TINY), tmp_path / "old")
    assert set(snapshot(tmp_path / "old")) >= set(before)


@pytest.mark.parametrize("name,text", [("config.yaml", "task: [unclosed\n"), ("results.json", '{"success_rate": 0.')])
def test_an_unreadable_file_of_the_folder_is_named(tmp_path, name, text):
    run = tmp_path / "run"
    fake_run_folder(run, *TINY, finished=True)
    (run / name).write_text(text)
    with pytest.raises(ConfigError, match=f"{re.escape(str(run / name))} cannot be read"):
        train.run_one(cfg_of(*TINY), run)


@contextmanager
def read_only(folder: Path):
    """folder and everything in it read-only; for root (to whom modes mean nothing) immutable."""
    paths = [str(p) for p in [folder, *folder.rglob("*")]]
    if os.geteuid() == 0:
        if subprocess.run(["chattr", "+i", *paths], capture_output=True).returncode != 0:
            pytest.skip("running as root on a file system without chattr +i: cannot make a folder read-only")
        undo = ["chattr", "-i", *paths]
    else:
        subprocess.run(["chmod", "-R", "a-w", str(folder)], check=True)
        undo = ["chmod", "-R", "u+w", str(folder)]
    try:
        yield
    finally:
        subprocess.run(undo, check=True)


def test_a_read_only_folder_is_skipped_when_finished_and_named_when_not(tmp_path):
    done, undone = tmp_path / "done", tmp_path / "undone"
    fake_run_folder(done, *QUICK, finished=True)
    fake_run_folder(undone, *QUICK, finished=False)
    with read_only(done), read_only(undone):
        skipped = run_cli(*QUICK, f"hydra.run.dir={done}", timeout=120)
        refused = run_cli(*QUICK, f"hydra.run.dir={undone}", timeout=120)
    assert skipped.returncode == 0, skipped.stderr[-2000:]
    assert "nothing to do" in skipped.stdout and f"{done}: success 50%, normalized return 0.250" in skipped.stdout
    assert refused.returncode == 2, refused.stderr[-2000:]
    line = last_line(refused)
    assert line.startswith(f"error: run folder {undone} is not writable"), line
    assert "Traceback" not in skipped.stderr + refused.stderr


def test_file_log_is_skipped_with_a_warning_when_it_cannot_be_written(tmp_path, monkeypatch, caplog):
    def refuse(path, *args, **kwargs):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(rundir.logging, "FileHandler", refuse)
    folder = rundir.RunFolder(seed=0, cfg=cfg_of(*TINY), run_dir=tmp_path, log=logging.getLogger("muscoord.pack.seed0"),
                              fresh=True)
    with caplog.at_level(logging.WARNING, logger="muscoord"), ExitStack() as cleanup:
        assert rundir.attach_log(folder, cleanup) is None
    assert "cannot write" in caplog.text and "train.log" in caplog.text


# ---------------------------------------------------------------------------- metrics.csv
COLUMNS = ["frames", "wall_time_s", "loss"]


@pytest.mark.parametrize("tail,why", [
    ("150,3.0,0.", "cut off before its end"),             # a partial line (no line end)
    ("150,3.0\n", "2 fields, not 3"),                     # missing fields
    ("1x0,3.0,0.5\n", "frames '1x0' is not a whole number"),
    ("100,3.0,0.5\n", "frames 100 does not follow 100"),  # a repeated frame
])
def test_a_torn_last_row_is_dropped_and_said(tmp_path, caplog, tail, why):
    path = tmp_path / "metrics.csv"
    path.write_text("frames,wall_time_s,loss\r\n50,1.0,0.5\r\n100,2.0,0.25\r\n" + tail)
    with caplog.at_level(logging.WARNING, logger="muscoord"):
        MetricsFile(path, COLUMNS).truncate_after(1000)
    assert why in caplog.text and "dropped 1 line(s)" in caplog.text
    with path.open() as f:
        assert [r["frames"] for r in csv.DictReader(f)] == ["50", "100"]
    MetricsFile(path, COLUMNS).append({"frames": 150, "wall_time_s": 3.0, "loss": 0.1})
    assert path.read_text().splitlines()[-1] == "150,3.0,0.1"
