"""Find and load training runs: every folder below the given ones with a run's config.yaml.

A run folder (written by `muscoord.training`) holds config.yaml and metrics.csv, and
results.json once finished (newer runs: episodes.csv beside it, the final evaluation per
episode; `Run.episodes`; and results_at/<frames>.json, the same full evaluation at every budget
of eval.at_frames and at total_frames: `Run.results_at`, {frames: dict}, empty without the folder).
A folder is taken as a run when its config.yaml names task.name, controller.tag, obs.name,
freq and seed (wandb's and hydra's own config.yaml files do not); folders below a run and
hidden folders are not searched.
A run that crashed at start is found too (status `crashed`): a folder with .hydra/,
train.log or checkpoint.pt but no run's config.yaml (its identity then comes from
.hydra/config.yaml; without one it is a `CrashedFolder`, known by its path only), or
a config.yaml without a single metrics.csv row. A run whose metrics.csv frames repeat
or go back (two processes on one folder) is `corrupt`: never counted as finished.
The body is part of a run's identity: `Run.body` = task.density x task.mass_scale
(mass_scale absent in older configs: 1.0), so runs that differ only in body mass
(`<sweep>/monoped/nominal/3hz/mc/density1000/seed0/`) are never taken for one another.
The learner is part of it too: `Run.algo` = algo.name (absent, as in conf/algo/sac.yaml: "sac",
TorchRL's SAC; "sb3_sac": stable-baselines3's); the report keeps the learners apart (grid.py).

    runs = find_runs("outputs/sweeps")       # list[Run], sorted by identity
    runs, unknown = scan("outputs/sweeps")   # and the crashed folders of unknown identity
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

from muscoord.evaluation import EPISODES_FILE, read_episodes

CONFIG, METRICS, RESULTS, LOG = "config.yaml", "metrics.csv", "results.json", "train.log"
RESULTS_AT = "results_at"  # <frames>.json (and <frames>.episodes.csv): full evaluations at budgets
CHECKPOINT, HYDRA = "checkpoint.pt", ".hydra"
STARTED = (HYDRA, LOG, CHECKPOINT)  # what a run leaves before (or without) its config.yaml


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
    crashed: str | None = None               # why it counts as crashed at start, if it does
    corrupt: str | None = None               # what is wrong with its metrics.csv, if anything
    # episodes.csv: {policy: {column: array [episodes]}} (muscoord.evaluation.read_episodes); None without
    episodes: dict | None = None
    episodes_error: str | None = None        # why an episodes.csv present could not be read
    algo: str = "sac"                        # algo.name: the learner (absent in config.yaml: "sac", TorchRL's)
    # results_at/<frames>.json: {frames: the full evaluation at that budget}; empty without results_at/
    results_at: dict[int, dict] = field(default_factory=dict)
    results_at_errors: list[str] = field(default_factory=list)  # results_at/ files that could not be read

    @property
    def finished(self) -> bool:
        """results.json, and nothing that makes its numbers doubtful (a crash at start, corrupt metrics)."""
        return self.results is not None and self.crashed is None and self.corrupt is None

    @property
    def status(self) -> str:
        """corrupt (metrics.csv frames repeat or go back) | crashed (at start) | finished |
        failed (train.log has an error) | unfinished (still running or killed)."""
        if self.corrupt:
            return "corrupt"
        if self.crashed:
            return "crashed"
        if self.finished:
            return "finished"
        return "failed" if self.error else "unfinished"

    @property
    def problem(self) -> str:
        """What the report says of a run it leaves out: the reasons and train.log's error, '' if none."""
        return "; ".join(p for p in (self.corrupt, self.crashed, self.error) if p)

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
    """task, controller, obs, freq, seed, total_frames, density, mass_scale, algo of a run's config.yaml, else None."""
    try:
        cfg = OmegaConf.load(path)

        def get(key: str, required: bool = True):
            # only these keys are resolved: Hydra's copy (.hydra/config.yaml) holds interpolations
            # whose resolvers (algo.gamma's) the report does not load
            value = OmegaConf.select(cfg, key)
            if value is None and required:
                raise KeyError(key)
            return value

        density, scale = _float(get("task.density", False)), _float(get("task.mass_scale", False))
        total = get("total_frames", False)
        algo = get("algo.name", False)
        return {
            "task": str(get("task.name")),
            "controller": str(get("controller.tag")),
            "obs": str(get("obs.name")),
            "freq": int(get("freq")),
            "seed": int(get("seed")),
            "total_frames": int(total) if total is not None else None,
            "density": density,
            "mass_scale": 1.0 if scale is None else scale,
            "algo": "sac" if algo is None else str(algo),
        }
    except Exception:  # not a run's config (wandb, hydra, broken yaml): not a run
        return None


def _float(text: str | None) -> float | None:
    try:
        value = float(text)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def read_results_at(folder: Path) -> tuple[dict[int, dict], list[str]]:
    """({frames: dict} of folder/results_at/<frames>.json, sorted by frames; why a file was skipped).

    A file is skipped (and said) when it is not a JSON object or its total_frames is not <frames>;
    other names (<frames>.episodes.csv, temp files) are not evaluations. No results_at/: ({}, [])."""
    at = folder / RESULTS_AT
    if not at.is_dir():
        return {}, []
    found, errors = {}, []
    for path in sorted(at.glob("*.json")):
        if not path.stem.isdigit():
            continue
        frames, name = int(path.stem), f"{RESULTS_AT}/{path.name}"
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            errors.append(f"unreadable {name}: {err}")
            continue
        if not isinstance(data, dict):
            errors.append(f"unreadable {name}: not a JSON object")
            continue
        said = data.get("total_frames")
        if said is not None and _float(said) != frames:
            errors.append(f"unreadable {name}: total_frames {said} is not {frames}")
            continue
        found[frames] = data
    return dict(sorted(found.items())), errors


class Metrics(NamedTuple):
    """What the report reads from a metrics.csv."""

    last_frame: int | None                   # frames of the last row; None without rows
    curve: list[tuple[int, float]]           # (frames, eval_normalized_return)
    evals: list[EvalPoint]
    disorder: str | None                     # where frames repeat or go back; None when they rise


def read_metrics(path: Path) -> Metrics:
    """The rows of a metrics.csv (absent: no rows).

    An evaluation row is one with any eval column filled in. A torn last line (no line
    end: a kill in mid-write) and rows without a numeric frames value are skipped. Frames
    rise from row to row in a sound file; where they repeat or go back (two processes
    appending to one file), `disorder` says how often and where first.
    """
    if not path.exists():
        return Metrics(None, [], [], None)
    lines = path.read_text(errors="replace").splitlines(keepends=True)
    if lines and not lines[-1].endswith(("\n", "\r")):
        lines.pop()  # torn
    last, curve, evals, bad, first_bad = None, [], [], 0, None
    for number, row in enumerate(csv.DictReader(lines), start=2):
        frames = _float(row.get("frames"))
        if frames is None:
            continue
        frames = int(frames)
        if last is not None and frames <= last:
            bad += 1
            if first_bad is None:
                how = "repeats" if frames == last else "goes back"
                first_bad = f"line {number}: frame {frames} {how} after {last}"
        last = frames
        point = EvalPoint(frames, **{k: _float(row.get(col)) for k, col in EVAL_COLUMNS.items()})
        if point.normalized_return is not None:
            curve.append((frames, point.normalized_return))
        if any(v is not None for v in point[1:]):
            evals.append(point)
    disorder = None
    if bad:
        disorder = (f"{METRICS} frames repeat or go back in {bad} row(s), first at {first_bad} "
                    "(two processes wrote this folder?): not counted as finished")
    return Metrics(last, curve, evals, disorder)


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


class CrashedFolder(NamedTuple):
    """A run folder that crashed at start and says nothing of its identity."""

    path: Path
    reason: str


def _started(folder: Path) -> list[str]:
    """The files and folders of STARTED that `folder` holds (a run began there)."""
    return [f"{name}/" if name == HYDRA else name for name in STARTED if (folder / name).exists()]


PACK_RECORD = "pack.log"  # what a pack's own folder holds beside Hydra's record (muscoord.pack)


def load_run(folder: Path) -> Run | CrashedFolder | None:
    """The Run of a run folder; a CrashedFolder for one that crashed before saying what it is;
    None for a folder that is no run (no run's config.yaml, nothing a run leaves)."""
    started = _started(folder)
    ident = _identity(folder / CONFIG)
    crashed = None
    if ident is None and (folder / PACK_RECORD).exists():
        return None  # a pack's own folder (.../seeds0-1-2): Hydra's record and pack.log; its members are runs
    if ident is None:
        if not started:
            return None
        what = "no config.yaml" if not (folder / CONFIG).exists() else "a config.yaml that is not a run's"
        crashed = f"crashed at start: {what} (found {', '.join(started)})"
        ident = _identity(folder / HYDRA / CONFIG)
        if ident is None:
            error = read_error(folder / LOG)
            return CrashedFolder(folder, crashed + (f": {error}" if error else ""))
    run = Run(path=folder, **ident, crashed=crashed)
    if (folder / RESULTS).exists():
        try:
            run.results = json.loads((folder / RESULTS).read_text())
        except json.JSONDecodeError as err:
            run.error = f"unreadable {RESULTS}: {err}"
    if (folder / EPISODES_FILE).exists():
        try:
            run.episodes = read_episodes(folder / EPISODES_FILE)
        except (OSError, ValueError, csv.Error) as err:
            run.episodes_error = f"unreadable {EPISODES_FILE}: {err}"
    run.results_at, run.results_at_errors = read_results_at(folder)
    run.last_frame, run.curve, run.evals, run.corrupt = read_metrics(folder / METRICS)
    if run.crashed is None and run.results is None and run.last_frame is None:
        run.crashed = f"crashed at start (or just started): config.yaml but no {METRICS} rows"
    if not run.finished and run.error is None:
        run.error = read_error(folder / LOG)
    return run


def scan(folder: str | Path) -> tuple[list[Run], list[CrashedFolder]]:
    """Every run at any depth below `folder` (itself included), sorted by identity, and every
    folder that crashed at start without an identity, sorted by path."""
    runs, unknown = [], []
    for root, dirs, files in os.walk(folder):
        found = load_run(Path(root)) if CONFIG in files or any(n in files or n in dirs for n in STARTED) else None
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        if isinstance(found, Run):
            runs.append(found)
            dirs[:] = []  # nothing below a run folder is another run
        elif found is not None:
            unknown.append(found)
    runs.sort(key=lambda r: (r.task, r.obs, -r.freq, r.controller, r.algo, r.body or 0.0, r.seed, str(r.path)))
    return runs, sorted(unknown, key=lambda c: str(c.path))


def find_runs(folder: str | Path) -> list[Run]:
    """Every run at any depth below `folder` (itself included), sorted by identity."""
    return scan(folder)[0]
