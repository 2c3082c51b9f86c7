"""A run keeps the precision it started with: precision.json in its folder.

    pack_precision(folders, device)      # (precision, {seed: why}, {seed: record or None}) of a pack
    record_precision(folder, p, why)     # precision.json, at a run's first start (atomic; once)

At its first start a run writes the precision it trains in (algo.precision, auto resolved
by muscoord.hardware.choose_precision) and why, in precision.json; every resume reads it and
trains in that precision, whatever auto would pick on the machine it resumes on (a pack
requeued by Slurm onto another node type, a run resumed on another CPU). A folder without
the file (a run started before muscoord wrote it) resumes with its config's precision,
resolved as at any start, and records it then. A pack trains in one precision: its members'
records must agree (a fresh member adopts theirs).

    {"precision": "fp32", "reason": "algo.precision=fp32, as configured", "algo.precision": "fp32",
     "device": "cpu", "machine": "AMD EPYC 7B13", "frames": 0}
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from muscoord.config import ConfigError
from muscoord import hardware
from muscoord.rundir import RunFolder, write_json_atomic

PRECISION_FILE = "precision.json"
PRECISIONS = ("fp32", "bf16")


def read_record(run_dir: Path) -> dict | None:
    """The folder's precision.json ({"precision", "reason", ...}), None where there is none;
    ConfigError naming the file where it cannot be read."""
    path = Path(run_dir) / PRECISION_FILE
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
        ok = isinstance(data, dict) and data.get("precision") in PRECISIONS and isinstance(data.get("reason"), str)
    except (OSError, ValueError) as err:
        ok, data = False, err
    if not ok:
        raise ConfigError(f"{path} cannot be read ({data!r:.200}): it holds the precision this run started with "
                          f"(\"precision\": fp32 or bf16, and \"reason\"); restore it, or remove it to resolve "
                          f"algo.precision again at the next start")
    return data


def _machine(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return str(hardware.cpu_info()["model"])


def pack_precision(folders: list[RunFolder], device) -> tuple[str, dict[int, str], dict[int, dict | None]]:
    """(the precision the pack of these claimed folders trains in, {seed: why}, {seed: its
    precision.json or None}). Members that recorded one keep it (they must agree, and agree
    with a fixed algo.precision); without any record, algo.precision is resolved here
    (`choose_precision`); a member without a record takes the pack's, said in its why."""
    cfg = folders[0].cfg
    asked = str(cfg.algo.get("precision", "fp32"))
    records = {f.seed: read_record(f.run_dir) for f in folders}
    kept = {seed: r["precision"] for seed, r in records.items() if r is not None}
    if len(set(kept.values())) > 1:
        said = ", ".join(f"seed {seed}: {p}" for seed, p in kept.items())
        raise ConfigError(f"pack of seeds {[f.seed for f in folders]}: its members started in different precisions "
                          f"({said}; their {PRECISION_FILE}), and a pack trains in one; train them in separate packs")
    if kept:
        precision = next(iter(kept.values()))
        if asked != "auto" and precision != asked:
            seed = next(iter(kept))
            path = next(f.run_dir for f in folders if f.seed == seed) / PRECISION_FILE
            raise ConfigError(f"{path} says the run started in {precision}, but its config says algo.precision={asked}; "
                              f"restore the config it started with, or remove the file")
        first = next(seed for seed in kept)
        why = {seed: (r["reason"] if r is not None else
                      f"{records[first]['reason']} (the pack's precision, kept by seed {first} since its first start)")
               for seed, r in records.items()}
        return precision, why, records
    precision, reason = hardware.choose_precision(asked, device)
    return precision, {seed: reason for seed in records}, records


def record_precision(folder: RunFolder, precision: str, reason: str, device, frames: int = 0) -> None:
    """precision.json in the folder, once (a resumed run keeps its own): atomic, its write
    failure a one-line TrainingError (`write_or_stop`)."""
    path = folder.run_dir / PRECISION_FILE
    if path.exists():
        return
    device = torch.device(device)
    data = {"precision": precision, "reason": reason, "algo.precision": str(folder.cfg.algo.get("precision", "fp32")),
            "device": str(device), "machine": _machine(device), "frames": int(frames)}
    folder.write_or_stop(lambda: write_json_atomic(data, path), f"{PRECISION_FILE} not written: ", path)
