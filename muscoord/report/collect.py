"""Find and load training runs: every folder below the given ones with a run's config.yaml.

A run folder (written by `muscoord.training`) holds config.yaml and metrics.csv, and
results.json once finished. A folder is taken as a run when its config.yaml names
task.name, controller.tag, obs.name, freq and seed (wandb's and hydra's own
config.yaml files do not); folders below a run and hidden folders are not searched.
The body is part of a run's identity: `Run.body` = task.density x task.mass_scale
(mass_scale absent in older configs: 1.0), so runs that differ only in body mass
(`<sweep>/monoped/nominal/3hz/mc/density1000/seed0/`) are never taken for one another.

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
from typing import NamedTuple

from omegaconf import OmegaConf

CONFIG, METRICS, RESULTS, LOG = "config.yaml", "metrics.csv", "results.json", "train.log"


class EvalPoint(NamedTuple):
    """One evaluation row of metrics.csv; a value is None where its column is empty or absent."""

    frames: int
    normalized_return: float | None
    success_rate: float | None       # fraction 0..1
    forward_speed: float | None      # m/s


EVAL_COLUMNS = {"normalized_return": "eval_normalized_return", "success_rate": "eval_success_rate",
                "forward_speed": "eval_forward_speed"}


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
    density: float | None = None             # task.density, kg/m^3
    mass_scale: float = 1.0                  # task.mass_scale (absent in older runs: 1.0)
    evals: list[EvalPoint] = field(default_factory=list)  # every evaluation row, in file order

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
    def body(self) -> float | None:
        """The body's identity: effective density task.density x task.mass_scale (kg/m^3), None without density."""
        return None if self.density is None else round(self.density * self.mass_scale, 6)

    @property
    def body_mass_kg(self) -> float | None:
        """Total body mass from results.json (newer runs only), else None."""
        return _float((self.results or {}).get("body_mass_kg"))

    @property
    def cell(self) -> tuple:
        """What a table cell pools over seeds: (task, freq, obs, controller)."""
        return (self.task, self.freq, self.obs, self.controller)


def _identity(path: Path) -> dict | None:
    """task, controller, obs, freq, seed, total_frames, density, mass_scale of a run's config.yaml, else None."""
    try:
        cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
        density, scale = _float(cfg["task"].get("density")), _float(cfg["task"].get("mass_scale"))
        return {
            "task": str(cfg["task"]["name"]),
            "controller": str(cfg["controller"]["tag"]),
            "obs": str(cfg["obs"]["name"]),
            "freq": int(cfg["freq"]),
            "seed": int(cfg["seed"]),
            "total_frames": int(cfg["total_frames"]) if cfg.get("total_frames") is not None else None,
            "density": density,
            "mass_scale": 1.0 if scale is None else scale,
        }
    except Exception:  # not a run's config (wandb, hydra, broken yaml): not a run
        return None


def _float(text: str | None) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def read_metrics(path: Path) -> tuple[int | None, list[tuple[int, float]], list[EvalPoint]]:
    """(last frame, [(frames, eval_normalized_return)], [EvalPoint]) of a metrics.csv.

    An evaluation row is one with any eval column filled in; a cut last line is skipped.
    """
    if not path.exists():
        return None, [], []
    last, curve, evals = None, [], []
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            frames = _float(row.get("frames"))
            if frames is None:
                continue
            last = int(frames)
            point = EvalPoint(last, **{k: _float(row.get(col)) for k, col in EVAL_COLUMNS.items()})
            if point.normalized_return is not None:
                curve.append((last, point.normalized_return))
            if any(v is not None for v in point[1:]):
                evals.append(point)
    return last, curve, evals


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
    run.last_frame, run.curve, run.evals = read_metrics(folder / METRICS)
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
    return sorted(runs, key=lambda r: (r.task, r.obs, -r.freq, r.controller, r.body or 0.0, r.seed, str(r.path)))
