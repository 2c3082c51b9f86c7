"""algo.precision on CPUs that have native bf16 and CPUs that emulate it (issue 20 item 3):
bf16 where it is emulated warns in one line, naming what it costs there; auto picks bf16 only
where it is fast (an AMX CPU, CUDA). The CPU flags are faked."""

import csv
import logging

import pytest
import torch

from muscoord import train
from muscoord.checks import validate
from muscoord import hardware
from test_training import cfg_of

TINY = ["logger=none", "progress=false", "freq=20", "total_frames=150", "algo.hidden=[16,16]", "algo.batch_size=16",
        "algo.warmup_frames=100", "eval.interval=150", "eval.episodes=1", "eval.final_episodes=1",
        "eval.final_stochastic=false", "checkpoint.interval=150"]
EMULATED = {"model": "Test EPYC", "flags": {"avx512f": False, "avx512_bf16": False, "amx_bf16": False},
            "native_bf16": False}
AMX = {"model": "Test Xeon", "flags": {"avx512f": True, "avx512_bf16": True, "amx_bf16": True}, "native_bf16": True}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def fake_cpu(monkeypatch, info):
    monkeypatch.setattr(hardware, "cpu_info", lambda: info)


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


def test_auto_picks_bf16_only_where_it_is_fast(monkeypatch):
    cfg = cfg_of("algo.precision=auto")
    validate(cfg)
    fake_cpu(monkeypatch, AMX)
    assert hardware.resolve_precision("auto", "cpu") == "bf16"
    fake_cpu(monkeypatch, EMULATED)
    assert hardware.resolve_precision("auto", "cpu") == "fp32"
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: True)
    assert hardware.resolve_precision("auto", "cuda") == "bf16"
    for fixed in ("fp32", "bf16"):
        assert hardware.resolve_precision(fixed, "cpu") == fixed


def test_auto_on_a_cpu_without_native_bf16_trains_as_fp32(tmp_path, monkeypatch):
    fake_cpu(monkeypatch, EMULATED)
    for precision in ("fp32", "auto"):
        train.run_one(cfg_of(*TINY, f"algo.precision={precision}", "device=cpu"), tmp_path / precision)

    def rows(name):
        with open(tmp_path / name / "metrics.csv") as f:
            return [{k: v for k, v in r.items() if k not in ("wall_time_s", "fps")} for r in csv.DictReader(f)]

    assert rows("fp32") == rows("auto")
