"""algo.precision on CPUs that have native bf16 and CPUs that emulate it (issues 20 and 28):
bf16 where it is emulated warns in one line, naming what it costs there; auto picks bf16 only
where the bf16 verdict (hardware.BF16_VERDICT) is "alike" and bf16 is native and fast (CUDA
with bf16, a CPU whose bf16 matmul measures >= 2x its fp32 one), else fp32; a run keeps the
precision it started with (precision.json). The CPU flags and the matmul timings are faked."""

import csv
import json
import logging
import os
import signal
import time

import pytest
import torch

from muscoord import train
from muscoord.checks import validate
from muscoord import hardware
from muscoord.config import ConfigError
from muscoord.learners import precision as records
from muscoord.packed_sac import PackedSAC
from muscoord.rundir import RunFolder
from muscoord.stopping import RunStopped
from test_training import cfg_of, read_frames

TINY = ["logger=none", "progress=false", "freq=20", "total_frames=150", "algo.hidden=[16,16]", "algo.batch_size=16",
        "algo.warmup_frames=100", "eval.interval=150", "eval.episodes=1", "eval.final_episodes=1",
        "eval.final_stochastic=false", "checkpoint.interval=150"]
EMULATED = {"model": "Test EPYC", "flags": {"avx512f": False, "avx512_bf16": False, "amx_bf16": False},
            "native_bf16": False}
AMX = {"model": "Test Xeon", "flags": {"avx512f": True, "avx512_bf16": True, "amx_bf16": True}, "native_bf16": True}
ZEN5 = {"model": "Test EPYC Zen 5", "flags": {"avx512f": True, "avx512_bf16": True, "amx_bf16": False},
        "native_bf16": True}
ARM = {"model": "Test Neoverse", "flags": {"avx512f": False, "avx512_bf16": False, "amx_bf16": False},
       "native_bf16": False}  # bf16 in hardware, no x86 flag names it: only the measurement tells


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def fake_cpu(monkeypatch, info):
    monkeypatch.setattr(hardware, "cpu_info", lambda: info)


def fake_matmuls(monkeypatch, fp32: float, bf16: float) -> list:
    """matmul_peak reads these GFLOP/s (one thread, 256³), the probe's cache emptied; the
    list returned collects the precisions measured."""
    measured = []
    monkeypatch.setattr(hardware, "_PROBE", {})

    def peak(precision, threads, size=256, seconds=1.0):
        measured.append(precision)
        return {"fp32": fp32, "bf16": bf16}[precision]

    monkeypatch.setattr(hardware, "matmul_peak", peak)
    return measured


def fake_machine(monkeypatch, info, fp32: float, bf16: float, cuda_bf16: bool = True) -> list:
    fake_cpu(monkeypatch, info)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: cuda_bf16)
    return fake_matmuls(monkeypatch, fp32, bf16)


def test_bf16_without_native_bf16_warns_in_one_line(tmp_path, monkeypatch, caplog):
    fake_cpu(monkeypatch, EMULATED)
    with caplog.at_level(logging.WARNING, logger="muscoord"):
        train.run_one(cfg_of(*TINY, "algo.precision=bf16", "device=cpu"), tmp_path / "run")
    lines = [r.getMessage() for r in caplog.records if "native bf16" in r.getMessage()]
    assert len(lines) == 1 and "\n" not in lines[0]
    line = lines[0]
    assert line.startswith("algo.precision=bf16 on Test EPYC, which has no native bf16 (no avx512_bf16 or amx_bf16)")
    assert "GFLOP/s against fp32's" in line and "x slower" in line and "algo.precision=fp32" in line
    assert line in (tmp_path / "run" / "train.log").read_text()


@pytest.mark.parametrize("precision,info", [("bf16", AMX), ("fp32", EMULATED)])
def test_no_warning_where_the_precision_is_native(tmp_path, monkeypatch, caplog, precision, info):
    fake_cpu(monkeypatch, info)
    with caplog.at_level(logging.WARNING, logger="muscoord"):
        train.run_one(cfg_of(*TINY, f"algo.precision={precision}", "device=cpu"), tmp_path / "run")
    assert "native bf16" not in caplog.text


# (CPU flags, fp32 GFLOP/s, bf16 GFLOP/s, auto's pick with the verdict "alike"): the measurement decides
MACHINES = [(AMX, 90.0, 360.0, "bf16"),       # AMX: 4x
            (ZEN5, 90.5, 354.0, "bf16"),      # avx512_bf16 (issue 28's Zen 5 EPYC): 3.9x
            (ZEN5, 90.0, 180.0, "bf16"),      # exactly 2x: fast enough
            (ZEN5, 90.0, 170.0, "fp32"),      # 1.9x: not
            (AMX, 90.0, 100.0, "fp32"),       # flags say native, the matmul does not run faster: fp32
            (ARM, 40.0, 100.0, "bf16"),       # no x86 flag, bf16 measured 2.5x: bf16
            (EMULATED, 90.0, 9.0, "fp32")]    # AVX2 only (this EPYC): emulated, 10x slower


@pytest.mark.parametrize("info,fp32,bf16,picked", MACHINES)
def test_auto_picks_bf16_where_the_verdict_is_alike_and_bf16_is_native_and_fast(monkeypatch, info, fp32, bf16, picked):
    validate(cfg_of("algo.precision=auto"))
    measured = fake_machine(monkeypatch, info, fp32, bf16)
    monkeypatch.setattr(hardware, "BF16_VERDICT", "alike")
    precision, why = hardware.choose_precision("auto", "cpu")
    assert precision == picked and hardware.resolve_precision("auto", "cpu") == picked
    assert why.startswith("algo.precision=auto: bf16 learns alike fp32 (the verdict), and ") and "\n" not in why
    assert f"{info['model']}'s bf16 matmul measured {bf16 / fp32:.2f}x its fp32 one" in why and why.endswith(picked)
    assert sorted(measured) == ["bf16", "fp32"]  # probed once per process: the second call read the cache
    for fixed in ("fp32", "bf16"):  # a fixed precision is itself, probed or not
        assert hardware.choose_precision(fixed, "cpu") == (fixed, f"algo.precision={fixed}, as configured")


@pytest.mark.parametrize("cuda_bf16", [True, False])
def test_auto_on_cuda_picks_bf16_where_the_device_supports_it(monkeypatch, cuda_bf16):
    measured = fake_machine(monkeypatch, EMULATED, 90.0, 9.0, cuda_bf16=cuda_bf16)
    monkeypatch.setattr(hardware, "BF16_VERDICT", "alike")
    assert hardware.resolve_precision("auto", "cuda") == ("bf16" if cuda_bf16 else "fp32")
    monkeypatch.setattr(hardware, "BF16_VERDICT", None)
    assert hardware.resolve_precision("auto", "cuda") == "fp32"
    assert measured == []  # a CUDA device is not probed


@pytest.mark.parametrize("verdict,said", [(None, "the bf16 learning verdict is not yet run"),
                                          ("differs", "the bf16 learning verdict found bf16 learns unlike fp32"),
                                          ("undecided", "the bf16 learning verdict could not tell bf16 from fp32")])
def test_auto_is_fp32_everywhere_until_the_verdict_says_alike(monkeypatch, verdict, said):
    """The verdict not run, against bf16 or undecided (today's BF16_VERDICT): fp32 on every machine,
    fast bf16 or not, and no probe spent on it."""
    assert hardware.BF16_VERDICT == "undecided"  # run on 2026-12-24: its CIs too wide to tell (docs/training.md)
    monkeypatch.setattr(hardware, "BF16_VERDICT", verdict)
    for info, fp32, bf16, _ in MACHINES:
        measured = fake_machine(monkeypatch, info, fp32, bf16)
        for device in ("cpu", "cuda"):
            precision, why = hardware.choose_precision("auto", device)
            assert precision == "fp32" and why.startswith("algo.precision=auto: ") and said in why
            assert why.endswith("-> fp32")
        assert measured == []
    monkeypatch.setattr(hardware, "BF16_VERDICT", "maybe")
    with pytest.raises(ValueError, match="BF16_VERDICT='maybe'; allowed: None, 'alike', 'differs', 'undecided'"):
        hardware.choose_precision("auto", "cpu")


def test_the_probe_takes_under_a_second_once_per_process(monkeypatch):
    monkeypatch.setattr(hardware, "_PROBE", {})
    start = time.perf_counter()
    rates = hardware.bf16_probe()
    assert time.perf_counter() - start < 1.0
    assert set(rates) == {"fp32", "bf16"} and all(rate > 0 for rate in rates.values())
    start = time.perf_counter()
    assert hardware.bf16_probe() is rates and time.perf_counter() - start < 0.01


def test_auto_on_a_cpu_without_native_bf16_trains_as_fp32(tmp_path, monkeypatch):
    fake_cpu(monkeypatch, EMULATED)
    for precision in ("fp32", "auto"):
        train.run_one(cfg_of(*TINY, f"algo.precision={precision}", "device=cpu"), tmp_path / precision)

    def rows(name):
        with open(tmp_path / name / "metrics.csv") as f:
            return [{k: v for k, v in r.items() if k not in ("wall_time_s", "fps")} for r in csv.DictReader(f)]

    assert rows("fp32") == rows("auto")


# ---------------------------------------------------------------------------- a run keeps its precision
def stop_at_update(monkeypatch, n) -> list:
    """The n-th PackedSAC.update sends this process SIGTERM (as Slurm's requeue would), once;
    the list returned collects every update's precision."""
    real, seen, calls = PackedSAC.update, [], {"n": 0}

    def update(self, batch):
        seen.append(self.precision)
        calls["n"] += 1
        if calls["n"] == n:
            os.kill(os.getpid(), signal.SIGTERM)
        return real(self, batch)

    monkeypatch.setattr(PackedSAC, "update", update)
    return seen


def test_a_run_started_in_bf16_resumes_in_bf16_where_auto_would_pick_fp32(tmp_path, monkeypatch):
    """Issue 28 acceptance 5: started with auto where bf16 is picked (the verdict faked "alike",
    an AMX CPU's flags and timings), stopped, resumed on a CPU that emulates bf16 (where auto
    picks fp32): it trains on in bf16, says so with the cost, and results.json names bf16."""
    monkeypatch.setattr(hardware, "BF16_VERDICT", "alike")
    fake_machine(monkeypatch, AMX, 90.0, 360.0)
    cfg, run = cfg_of(*TINY, "algo.precision=auto", "device=cpu"), tmp_path / "run"
    seen = stop_at_update(monkeypatch, 20)  # in the update after frame 120
    with pytest.raises(RunStopped, match="SIGTERM"):
        train.run_one(cfg, run)
    assert set(seen) == {"bf16"} and torch.load(run / "checkpoint.pt", weights_only=False)["frames"] == 120
    record = json.loads((run / "precision.json").read_text())
    started = ("algo.precision=auto: bf16 learns alike fp32 (the verdict), and Test Xeon's bf16 matmul measured "
               "4.00x its fp32 one (360.0 against 90.0 GFLOP/s; native and fast at >= 2x) -> bf16")
    assert record == {"precision": "bf16", "reason": started, "algo.precision": "auto", "device": "cpu",
                      "machine": "Test Xeon", "frames": 0}
    assert f"precision bf16: {started} (recorded in precision.json: a resume keeps it)" in (run / "train.log").read_text()

    fake_machine(monkeypatch, EMULATED, 90.0, 9.0)  # another CPU: auto would pick fp32 here
    assert hardware.resolve_precision("auto", "cpu") == "fp32"
    seen.clear()
    results = train.run_one(cfg, run)
    assert len(seen) == 30 and set(seen) == {"bf16"}  # frames 121..150: each update in bf16
    assert results["precision"] == "bf16" and results["precision_reason"] == started
    assert json.loads((run / "results.json").read_text())["precision"] == "bf16"
    assert json.loads((run / "results_at" / "150.json").read_text())["precision"] == "bf16"
    assert json.loads((run / "precision.json").read_text()) == record  # written once, at the first start
    log = (run / "train.log").read_text()
    assert f"precision bf16: {started} (kept from the run's first start, precision.json)" in log
    kept = [line for line in log.splitlines() if "bf16 kept from this run's first start" in line]
    assert len(kept) == 1 and "WARNING" in kept[0]
    assert ("bf16 kept from this run's first start (precision.json) on Test EPYC, which has no native bf16 (no "
            "avx512_bf16 or amx_bf16): its matmuls are emulated, 9.0 GFLOP/s against fp32's 90.0 here (10x slower") in kept[0]
    assert read_frames(run / "metrics.csv") == [50, 100, 120, 150]


def test_a_folder_without_precision_json_resumes_with_its_config_s_precision(tmp_path, monkeypatch):
    """A run started before precision.json existed (here: stopped, its file removed) resumes
    with its config's precision as before, fast bf16 or not, and records it then."""
    monkeypatch.setattr(hardware, "BF16_VERDICT", "alike")
    fake_machine(monkeypatch, AMX, 90.0, 360.0)  # auto would pick bf16 here
    cfg, run = cfg_of(*TINY, "algo.precision=fp32", "device=cpu"), tmp_path / "run"
    seen = stop_at_update(monkeypatch, 20)
    with pytest.raises(RunStopped):
        train.run_one(cfg, run)
    (run / "precision.json").unlink()
    seen.clear()
    results = train.run_one(cfg, run)
    assert set(seen) == {"fp32"} and results["precision"] == "fp32"
    assert results["precision_reason"] == "algo.precision=fp32, as configured"
    assert json.loads((run / "precision.json").read_text())["frames"] == 120  # recorded at the resume
    assert ("precision fp32: algo.precision=fp32, as configured (no precision.json: a run started before muscoord "
            "recorded its precision resumes with its config's, recorded from here on)") in (run / "train.log").read_text()


def _folders(tmp_path, cfg, kept: dict) -> list[RunFolder]:
    folders = []
    for seed, precision in kept.items():
        run_dir = tmp_path / f"seed{seed}"
        run_dir.mkdir(parents=True)
        if precision is not None:
            (run_dir / "precision.json").write_text(json.dumps({"precision": precision, "reason": f"why {seed}"}))
        folders.append(RunFolder(seed=seed, cfg=cfg, run_dir=run_dir, log=logging.getLogger("test"), fresh=False))
    return folders


def test_a_pack_trains_in_the_precision_its_members_started_with(tmp_path, monkeypatch):
    monkeypatch.setattr(hardware, "BF16_VERDICT", None)  # auto: fp32 now, but the records rule
    auto = cfg_of(*TINY, "algo.precision=auto")
    folders = _folders(tmp_path / "a", auto, {0: "bf16", 1: None})  # seed 1: fresh, or started before the file
    precision, why, _ = records.pack_precision(folders, "cpu")
    assert precision == "bf16" and why == {0: "why 0", 1: "why 0 (the pack's precision, kept by seed 0 since its "
                                                               "first start)"}
    with pytest.raises(ConfigError, match=r"started in different precisions \(seed 0: bf16, seed 1: fp32; their "
                                          r"precision.json\), and a pack trains in one"):
        records.pack_precision(_folders(tmp_path / "b", auto, {0: "bf16", 1: "fp32"}), "cpu")
    with pytest.raises(ConfigError, match="says the run started in bf16, but its config says algo.precision=fp32"):
        records.pack_precision(_folders(tmp_path / "c", cfg_of(*TINY, "algo.precision=fp32"), {0: "bf16"}), "cpu")
    (broken,) = _folders(tmp_path / "d", auto, {0: None})
    (broken.run_dir / "precision.json").write_text("{not json")
    with pytest.raises(ConfigError, match="precision.json cannot be read"):
        records.pack_precision([broken], "cpu")
    assert records.pack_precision(_folders(tmp_path / "e", auto, {0: None}), "cpu")[0] == "fp32"
