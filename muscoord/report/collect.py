"""Find and load training runs: every folder below the given ones with a run's config.yaml.

A run folder (written by `muscoord.training`) holds config.yaml and metrics.csv, and
results.json once finished. A folder is taken as a run when its config.yaml names
task.name, controller.tag, obs.name, freq and seed (wandb's and hydra's own
config.yaml files do not); folders below a run and hidden folders are not searched.

    runs = find_runs(["outputs/sweeps"])     # list[Run], sorted by identity
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import OmegaConf

CONFIG, METRICS, RESULTS, LOG = "config.yaml", "metrics.csv", "results.json", "train.log"


@dataclass
class Run:
    """One run folder: identity, final results (None when unfinished) and eval curve."""

    path: Path
    task: str
    controller: str
    obs: str
    freq: int
    seed: int
    total_frames: int | None
    results: dict | None = None
    last_frame: int | None = None            # last row of metrics.csv; None without rows
    error: str | None = None                 # last error line of train.log, if any
    curve: list[tuple[int, float]] = field(default_factory=list)  # (frames, eval normalized return)

    @property
    def finished(self) -> bool:
        return self.results is not None

    @property
    def status(self) -> str:
        """finished | failed (train.log has an error) | unfinished (still running or killed)."""
        if self.finished:
            return "finished"
        return "failed" if self.error else "unfinished"

    @property
    def cell(self) -> tuple:
        """What a table cell pools over seeds: (task, freq, obs, controller)."""
        return (self.task, self.freq, self.obs, self.controller)


def _identity(path: Path) -> dict | None:
    """task, controller, obs, freq, seed, total_frames of a run's config.yaml, else None."""
    try:
        cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
        return {
            "task": str(cfg["task"]["name"]),
            "controller": str(cfg["controller"]["tag"]),
            "obs": str(cfg["obs"]["name"]),
            "freq": int(cfg["freq"]),
            "seed": int(cfg["seed"]),
            "total_frames": int(cfg["total_frames"]) if cfg.get("total_frames") is not None else None,
        }
    except Exception:  # not a run's config (wandb, hydra, broken yaml): not a run
        return None


def _float(text: str | None) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def read_metrics(path: Path) -> tuple[int | None, list[tuple[int, float]]]:
    """(last frame, [(frames, eval_normalized_return)]) of a metrics.csv; a cut last line is skipped."""
    if not path.exists():
        return None, []
    last, curve = None, []
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            frames = _float(row.get("frames"))
            if frames is None:
                continue
            last = int(frames)
            value = _float(row.get("eval_normalized_return"))
            if value is not None:
                curve.append((last, value))
    return last, curve


_LEVEL = re.compile(r"(?:^|[\s\[])(ERROR|CRITICAL)[\]\s]+(?:-\s*)?(.*)")
_EXCEPTION = re.compile(r"^\w*(Error|Exception)\b.*")


def read_error(path: Path) -> str | None:
    """The last ERROR line of train.log (or an exception's last line), None without one."""
    if not path.exists():
        return None
    found = None
    for line in path.read_text(errors="replace").splitlines():
        match = _LEVEL.search(line)
        if match:
            found = match.group(2).strip() or line.strip()
        elif _EXCEPTION.match(line.strip()):
            found = line.strip()
    return found


def load_run(folder: Path) -> Run | None:
    """The Run of a folder holding a run's config.yaml, else None."""
    ident = _identity(folder / CONFIG)
    if ident is None:
        return None
    run = Run(path=folder, **ident)
    if (folder / RESULTS).exists():
        try:
            run.results = json.loads((folder / RESULTS).read_text())
        except json.JSONDecodeError as err:
            run.error = f"unreadable {RESULTS}: {err}"
    run.last_frame, run.curve = read_metrics(folder / METRICS)
    if not run.finished and run.error is None:
        run.error = read_error(folder / LOG)
    return run


def find_runs(folder: str | Path) -> list[Run]:
    """Every run at any depth below `folder` (itself included), sorted by identity."""
    runs = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        if CONFIG in files:
            run = load_run(Path(root))
            if run is not None:
                runs.append(run)
                dirs[:] = []  # nothing below a run folder is another run
    return sorted(runs, key=lambda r: (r.task, r.obs, -r.freq, r.controller, r.seed, str(r.path)))
