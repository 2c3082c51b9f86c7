"""Checkpoints (issue 13): sized to the run, the previous one kept, a fallback when the latest
is unreadable, a clear word on a full disk, stale temp files removed, provenance recorded."""

import errno
import json
import logging
import os
import shutil
import socket
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from muscoord import checkpoint as ck
from muscoord import policies, train
from muscoord import provenance as prov
from muscoord.learners import member_state
from muscoord.learners import sb3 as sb3_glue
from muscoord.rundir import TrainingError
from muscoord.bench.torchrl_sac import make_sac
from muscoord.config import CONF_DIR, ConfigError
from muscoord.metrics import MetricsFile

TINY = ["logger=none", "progress=false", "freq=20", "algo.hidden=[32,32]", "algo.batch_size=32",
        "algo.warmup_frames=100", "frames_per_batch=50", "eval.episodes=2", "eval.final_episodes=2",
        "eval.final_stochastic=false"]
# 200 frames, a checkpoint every 100: checkpoint.pt holds frame 200, checkpoint.prev.pt frame 100
RUN = [*TINY, "total_frames=200", "checkpoint.interval=100", "eval.interval=200"]


def cfg_of(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A real tiny monoped run, finished: (config, folder). Tests copy the folder."""
    cfg = cfg_of(*RUN)
    run = tmp_path_factory.mktemp("finished") / "run"
    train.run_one(cfg, run)
    return cfg, run


def copy_unfinished(finished, tmp_path) -> Path:
    """A copy of the finished run without results.json: rerunning it resumes."""
    run = tmp_path / "run"
    shutil.copytree(finished[1], run)
    (run / "results.json").unlink()
    (run / "train.log").write_text("")
    return run


def frames_of(path: Path) -> int:
    return torch.load(path, weights_only=False)["frames"]


def metric_frames(run: Path) -> list[int]:
    import csv

    with (run / "metrics.csv").open() as f:
        return [int(r["frames"]) for r in csv.DictReader(f)]


# ---------------------------------------------------------------------------- size
def test_run_keeps_latest_and_previous_checkpoint_with_only_the_stored_rows(finished):
    _, run = finished
    assert frames_of(run / "checkpoint.pt") == 200 and frames_of(run / "checkpoint.prev.pt") == 100
    replay = torch.load(run / "checkpoint.pt", weights_only=False)["replay"]
    assert replay["size"] == 200 and replay["fields"]["observation"].shape == (200, 11)
    # 200 rows of ~126 bytes and three 32x32 networks with their optimizers: tens of kB,
    # where a whole 1e6-row buffer weighed ~126 MB
    assert (run / "checkpoint.pt").stat().st_size < 1_000_000
    assert not list(run.glob("*.tmp"))


def monoped_state(rows: int, hidden=(256, 256)) -> dict:
    """The checkpoint dict the loop writes for a monoped MC run with `rows` stored transitions."""
    cfg = cfg_of(f"algo.hidden=[{','.join(map(str, hidden))}]")
    sac = make_sac(cfg.algo, obs_dim=11, action_dim=8, gamma=0.9, device="cpu")
    replay = TensorDictReplayBuffer(storage=LazyTensorStorage(rows), batch_size=256)
    replay.extend(TensorDict({
        "observation": torch.randn(rows, 11), "action": torch.rand(rows, 8) * 2 - 1,
        ("next", "observation"): torch.randn(rows, 11), ("next", "reward"): torch.randn(rows, 1),
        ("next", "done"): torch.zeros(rows, 1, dtype=torch.bool),
        ("next", "terminated"): torch.zeros(rows, 1, dtype=torch.bool),
    }, batch_size=[rows]))
    return {"frames": rows, "wall_time_s": 1.0, "sac": sac.state_dict(), "rng": sb3_glue.rng_state(),
            "train_episodes": [0], "config": OmegaConf.to_container(cfg, resolve=True),
            "replay": ck.replay_state(replay)}


def test_default_size_1500_frame_monoped_checkpoint_is_under_10_mb(tmp_path):
    ck.save_checkpoint(monoped_state(1500), tmp_path / "checkpoint.pt")
    size = (tmp_path / "checkpoint.pt").stat().st_size
    assert size <= 10_000_000, size


@pytest.mark.parametrize("total,per_batch,num_envs,mirrored,buffer_size,expected", [
    (300, 50, 1, False, 1_000_000, 300),
    (320, 50, 1, False, 1_000_000, 350),        # the collector's last batch runs past total_frames
    (300, 50, 4, False, 1_000_000, 400),        # batches of 50 x 4 frames
    (100_000, 50, 1, True, 1_000_000, 200_000),  # the biped stores each transition mirrored too
    (100_000, 50, 1, False, 30_000, 30_000),    # never above algo.buffer_size
])
def test_replay_capacity_is_what_the_run_can_store(total, per_batch, num_envs, mirrored, buffer_size, expected):
    assert ck.replay_capacity(total, per_batch, num_envs, mirrored, buffer_size) == expected


def test_biped_run_stores_every_frame_twice_within_its_capacity(tmp_path):
    cfg = cfg_of(*TINY, "task=biped", "total_frames=100", "algo.warmup_frames=50", "eval.interval=100",
                 "eval.episodes=1", "eval.final_episodes=1")
    train.run_one(cfg, tmp_path / "run")
    replay = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)["replay"]
    # 2 batches of 50 frames, each stored as is and mirrored: exactly the capacity, never wrapped
    assert replay["capacity"] == 200 and replay["size"] == 200 and replay["cursor"] == 0


# ---------------------------------------------------------------------------- exact replay
def rows_batch(n, start):
    return TensorDict({"observation": torch.arange(start, start + n, dtype=torch.float32)[:, None].expand(n, 3),
                       ("next", "reward"): -torch.arange(start, start + n, dtype=torch.float32)[:, None]},
                      batch_size=[n])


@pytest.mark.parametrize("capacity", [100, 12])  # 12: the ring has wrapped, the cursor is mid-buffer
def test_resumed_buffer_equals_the_saved_one_row_for_row(tmp_path, capacity):
    saved = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity), batch_size=4)
    for i in range(4):
        saved.extend(rows_batch(5, 5 * i))
    ck.save_checkpoint({"replay": ck.replay_state(saved)}, tmp_path / "checkpoint.pt")
    state, _ = ck.load_checkpoint(tmp_path / "checkpoint.pt", required=("replay",))
    resumed = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity), batch_size=4)
    ck.load_replay_state(resumed, state["replay"])
    assert len(resumed) == len(saved) == min(20, capacity)
    assert (resumed.storage[:len(resumed)] == saved.storage[:len(saved)]).all()
    assert resumed.writer.state_dict() == saved.writer.state_dict()
    for buffer in (saved, resumed):  # the next write lands in the same slots
        buffer.extend(rows_batch(3, 100))
    assert (resumed.storage[:len(resumed)] == saved.storage[:len(saved)]).all()
    torch.manual_seed(7)
    a = saved.sample()
    torch.manual_seed(7)
    assert (resumed.sample() == a).all()


def test_whole_buffer_state_of_older_checkpoints_loads_its_filled_rows():
    old = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=4)
    for i in range(3):
        old.extend(rows_batch(5, 5 * i))
    resumed = TensorDictReplayBuffer(storage=LazyTensorStorage(15), batch_size=4)
    ck.load_replay_state(resumed, old.state_dict())
    assert len(resumed) == 15 and (resumed.storage[:15] == old.storage[:15]).all()
    assert resumed.writer.state_dict()["_cursor"] == 15 % 15


# ---------------------------------------------------------------------------- fallback
def corrupt(path: Path, how: str) -> None:
    if how == "truncated":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif how == "garbage":
        path.write_bytes(os.urandom(4096))
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "wrong_dict":
        torch.save({"frames": 999, "something": 1}, path)


@pytest.mark.parametrize("how", ["truncated", "garbage", "empty", "wrong_dict"])
def test_unreadable_latest_checkpoint_falls_back_to_the_previous(finished, tmp_path, how, caplog):
    run = tmp_path / "run"
    shutil.copytree(finished[1], run)
    corrupt(run / "checkpoint.pt", how)
    with caplog.at_level(logging.WARNING, logger="muscoord"):
        state, used = ck.load_checkpoint(run / "checkpoint.pt", required=member_state.RESUME_KEYS)
    assert used == run / "checkpoint.prev.pt" and state["frames"] == 100
    assert str(run / "checkpoint.pt") in caplog.text and str(run / "checkpoint.prev.pt") in caplog.text
    assert "frame 100" in caplog.text
    with caplog.at_level(logging.WARNING, logger="muscoord"):  # load_policy (runners.evaluate, analyze) too
        assert policies.load_policy(run)[2] == 100


def test_resume_from_a_truncated_latest_goes_on_from_the_previous(finished, tmp_path):
    cfg, _ = finished
    run = copy_unfinished(finished, tmp_path)
    corrupt(run / "checkpoint.pt", "truncated")
    stale = run / "checkpoint.pt.some-other-host.4242.tmp"
    stale.write_bytes(b"half a checkpoint")
    results = train.run_one(cfg, run)
    log = (run / "train.log").read_text()
    assert "checkpoint.pt is unreadable" in log and "checkpoint.prev.pt (frame 100)" in log
    assert "from frame 100" in log
    assert metric_frames(run) == [50, 100, 150, 200] and results["total_frames"] == 200
    assert frames_of(run / "checkpoint.pt") == 200
    assert frames_of(run / "checkpoint.prev.pt") == 100  # the good previous one was kept, not the broken file
    assert not stale.exists()


def test_both_checkpoints_unreadable_is_one_clear_error(finished, tmp_path):
    cfg, _ = finished
    run = copy_unfinished(finished, tmp_path)
    corrupt(run / "checkpoint.pt", "garbage")
    corrupt(run / "checkpoint.prev.pt", "wrong_dict")
    with pytest.raises(TrainingError) as err:
        train.run_one(cfg, run)
    message = str(err.value)
    assert "\n" not in message
    for words in ("checkpoint.pt", "checkpoint.prev.pt", "lacks 'wall_time_s'", "frame 999", "delete"):
        assert words in message, message
    assert "no readable checkpoint" in (run / "train.log").read_text()
    with pytest.raises(ConfigError, match="no readable checkpoint"):
        policies.load_policy(run)


# ---------------------------------------------------------------------------- disk full
def full_disk_save(kind):
    def save(obj, f, *args, **kwargs):
        f.write(b"PK\x03\x04 partial")
        if kind == "oserror":
            raise OSError(errno.ENOSPC, "No space left on device")
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 576 vs 534")
    return save


@pytest.mark.parametrize("kind", ["oserror", "torch_runtime_error"])
def test_full_disk_keeps_the_checkpoints_and_says_no_space(tmp_path, monkeypatch, kind):
    path = tmp_path / "checkpoint.pt"
    ck.save_checkpoint({"frames": 1}, path)
    ck.save_checkpoint({"frames": 2}, path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    monkeypatch.setattr(torch, "save", full_disk_save(kind))
    with pytest.raises(ck.DiskFullError) as err:
        ck.save_checkpoint({"frames": 3}, path)
    assert "no space left on device" in str(err.value) and str(path) in str(err.value)
    assert "\n" not in str(err.value)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # no temp file, both intact


def test_full_disk_during_a_run_stops_it_with_a_clear_word(finished, tmp_path, monkeypatch):
    cfg, _ = finished
    run = copy_unfinished(finished, tmp_path)
    (run / "checkpoint.pt").unlink()  # resume from frame 100; the checkpoint at frame 200 cannot be written
    monkeypatch.setattr(torch, "save", full_disk_save("oserror"))
    with pytest.raises(TrainingError, match="frame 200 not written: no space left on device") as err:
        train.run_one(cfg, run)
    assert str(run / "checkpoint.pt") in str(err.value)
    assert frames_of(run / "checkpoint.prev.pt") == 100 and not list(run.glob("*.tmp"))
    assert "no space left on device" in (run / "train.log").read_text()


def test_full_disk_at_a_metrics_row_stops_the_run_with_a_clear_word(finished, tmp_path, monkeypatch):
    cfg, _ = finished
    run = copy_unfinished(finished, tmp_path)
    (run / "checkpoint.pt").unlink()  # resume from frame 100

    def full_append(self, row):
        with self.path.open("a") as f:
            f.write("150,1.0,")  # a torn row, as a full disk leaves it
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(MetricsFile, "append", full_append)
    with pytest.raises(TrainingError, match="no space left on device writing .*metrics.csv") as err:
        train.run_one(cfg, run)
    assert "\n" not in str(err.value)
    monkeypatch.undo()
    assert train.run_one(cfg, run)["total_frames"] == 200  # space again: the torn row goes, it finishes
    assert metric_frames(run) == [50, 100, 150, 200]


def test_full_disk_at_results_json_keeps_the_run_resumable(finished, tmp_path, monkeypatch):
    cfg, _ = finished
    run = copy_unfinished(finished, tmp_path)
    real_open = open

    def full_open(file, mode="r", *args, **kwargs):
        if str(file).endswith(".tmp") and "results.json" in str(file):
            f = real_open(file, mode, *args, **kwargs)
            f.write(b'{"half": ')
            f.close()
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(ck, "open", full_open, raising=False)
    with pytest.raises(TrainingError, match="results.json not written.*no space left on device"):
        train.run_one(cfg, run)
    assert not (run / "results.json").exists() and not list(run.glob("*.tmp"))
    monkeypatch.undo()
    assert train.run_one(cfg, run)["total_frames"] == 200  # space again: it finishes


def test_real_full_filesystem(tmp_path):
    """A 256 kB tmpfs (root only): torch.save really fails there, and the words are the same."""
    mount = tmp_path / "small"
    mount.mkdir()
    try:
        subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)], check=True,
                       capture_output=True, timeout=20)
    except (OSError, subprocess.SubprocessError):
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        path = mount / "checkpoint.pt"
        ck.save_checkpoint({"frames": 1, "x": torch.zeros(1000)}, path)
        before = path.read_bytes()
        with pytest.raises(ck.DiskFullError, match="no space left on device"):
            ck.save_checkpoint({"frames": 2, "x": torch.zeros(1_000_000)}, path)
        assert path.read_bytes() == before and not list(mount.glob("*.tmp"))
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True, timeout=20)


# ---------------------------------------------------------------------------- temp files
def test_stale_temp_files_are_removed_and_live_ones_kept(tmp_path):
    host = socket.gethostname()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        names = {
            f"checkpoint.pt.{host}.{dead.pid}.tmp": True,      # a process of this host that is gone
            f"checkpoint.pt.{host}.{live.pid}.tmp": False,     # one that is still writing
            f"checkpoint.pt.{host}.{os.getpid()}.tmp": False,  # this process's own
            "checkpoint.pt.other-node.cluster.123.tmp": True,  # another host: the lock says nobody writes here
            "results.json.tmp": True,                          # older versions' names
            "notes.tmp": False,                                # not ours
        }
        for name in names:
            (tmp_path / name).write_text("x")
        removed = {p.name for p in ck.remove_stale_temps(tmp_path)}
        assert removed == {name for name, stale in names.items() if stale}
        assert {p.name for p in tmp_path.iterdir()} == {name for name, stale in names.items() if not stale}
    finally:
        live.kill()
        live.wait()


def test_temp_names_carry_host_and_pid(tmp_path):
    assert ck.temp_path(tmp_path / "checkpoint.pt").name == f"checkpoint.pt.{socket.gethostname()}.{os.getpid()}.tmp"


# ---------------------------------------------------------------------------- provenance
def test_results_and_config_record_versions_and_git_revision(finished):
    _, run = finished
    results = json.loads((run / "results.json").read_text())
    config = OmegaConf.to_container(OmegaConf.load(run / "config.yaml"))
    for record in (results["provenance"], config["provenance"]):
        assert record["versions"] == {name: metadata.version(name) for name in
                                      ("torch", "torchrl", "tensordict", "mujoco", "numpy", "muscoord")}
        head = subprocess.run(["git", "-C", str(prov.CODE_ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
        if head.returncode == 0:  # a checkout: the revision the run started at is HEAD or behind it
            revision = record["git"]["revision"]
            assert len(revision) == 40 and isinstance(record["git"]["dirty"], bool)
            ancestor = subprocess.run(["git", "-C", str(prov.CODE_ROOT), "merge-base", "--is-ancestor",
                                       revision, "HEAD"], capture_output=True)
            assert ancestor.returncode == 0, revision
    assert results["success_rate"] is not None and results["task"] == "monoped"  # the usual fields stay flat


def test_no_git_or_no_checkout_omits_the_revision(monkeypatch, tmp_path):
    monkeypatch.setattr(prov, "CODE_ROOT", tmp_path)  # not a checkout
    assert "git" not in prov.provenance()

    def no_git(*args, **kwargs):
        raise FileNotFoundError("git")

    monkeypatch.setattr(prov.subprocess, "run", no_git)
    record = prov.provenance()
    assert "git" not in record and record["versions"]["torch"] == metadata.version("torch")


def test_resume_ignores_a_different_provenance(finished, tmp_path):
    cfg, _ = finished
    run = tmp_path / "run"
    shutil.copytree(finished[1], run)
    saved = OmegaConf.load(run / "config.yaml")
    saved.provenance.versions.torch = "1.0.0"
    saved.provenance.git = {"revision": "0" * 40, "dirty": True}
    OmegaConf.save(saved, run / "config.yaml")
    assert train.run_one(cfg, run)["total_frames"] == 200  # the complete run is still recognised
    assert policies.load_policy(run)[2] == 200


def test_cuda_rng_state_is_kept_and_restored(monkeypatch):
    states = [torch.tensor([1, 2, 3], dtype=torch.uint8), torch.tensor([4, 5], dtype=torch.uint8)]
    restored = {}
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    monkeypatch.setattr(torch.cuda, "get_rng_state_all", lambda: [s.clone() for s in states])
    monkeypatch.setattr(torch.cuda, "set_rng_state", lambda s, device: restored.__setitem__(device, s))
    state = sb3_glue.rng_state()
    assert [s.tolist() for s in state["cuda"]] == [[1, 2, 3], [4, 5]]
    sb3_glue.set_rng_state(state)
    assert {d: s.tolist() for d, s in restored.items()} == {0: [1, 2, 3], 1: [4, 5]}
