"""What a run records while it trains, the same for every learner (docs/experiment.md §7-§8).

    record = RunRecord.open(folder, terms, bound, resumed=(frames, wall, file) | None)
    record.frames += 1; record.add_episode(...); record.record_losses({...})   # per step / update
    due = record.due(stop_requested)          # Due(row, evaluate, checkpoint) after a step
    record.write_row(evaluation)              # metrics.csv row, unstable warning, dashboard
    record.saved()                            # after the learner wrote checkpoint.pt
    record.finish(policy, eval_env, ...)      # final evaluation, episodes.csv, results.json

One cadence for every learner, in frames (control steps of this run): a metrics.csv row
every `metrics_interval` frames, at every evaluation (`eval.interval`) and every checkpoint
(`checkpoint.interval`, at total_frames and when a signal stops the run). A row averages
the losses of the updates and the returns and reward terms of the episodes finished since
the row before. A non-finite loss stops the run (`record_losses` -> False) with one message,
whichever learner computed it.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np
import torch
from omegaconf import DictConfig
from tqdm.auto import tqdm

from muscoord.checkpoint import remove_stale_temps
from muscoord.checks import metrics_interval
from muscoord.evaluation import evaluate, scalars, write_episodes
from muscoord.loggers import close_logger, make_logger
from muscoord.metrics import MetricsFile
from muscoord.provenance import provenance
from muscoord.threads import eval_threads, torch_threads
from muscoord.checks import budgets
from muscoord.rundir import (CHECKPOINT, EPISODES, METRICS, RESULTS, RESULTS_AT, RunFolder,
                              set_aside_for_extension, write_json_atomic)

LOSS_COLUMNS = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")
EVAL_COLUMNS = {"eval_return": "return_mean", "eval_normalized_return": "normalized_return_mean",
                "eval_return_std": "return_std", "eval_success_rate": "success_rate",
                "eval_forward_speed": "forward_speed_mean"}  # metrics.csv column -> evaluate() key
# Seconds between progress-bar redraws: on a terminal, and into a log file (a Slurm job's
# output, a pipe), where each redraw is kept, so a 45-minute run writes ~45 of them.
PROGRESS_SECONDS_TTY, PROGRESS_SECONDS_LOG = 1.0, 60.0
TRAINING, DONE, FAILED = "training", "done", "failed"


def metric_columns(term_names) -> list[str]:
    """metrics.csv's columns, in order, for a body with these reward terms."""
    return (
        ["frames", "wall_time_s", "fps", "episodes", "unstable_episodes", "train_return",
         "train_normalized_return"]
        + [f"train_{t}" for t in term_names]
        + list(EVAL_COLUMNS)
        + list(LOSS_COLUMNS)
    )


def running_mean(values: list[float]) -> float:
    """Left-to-right sum / count: how the packed learner averages a row's losses."""
    return sum(values, 0.0) / len(values)


def numpy_mean(values: list[float]) -> float:
    """numpy's (pairwise) mean: how the SB3 learner averages a row's losses."""
    return float(np.mean(values))


@dataclass
class Interval:
    """What one run saw since its last metrics row: its updates' losses, its finished episodes."""

    losses: dict = field(default_factory=dict)  # column -> [value per update]
    returns: list = field(default_factory=list)
    unstable: int = 0
    terms: dict = field(default_factory=dict)  # term name -> [episode sums]

    def add_losses(self, losses: dict) -> None:
        for key, value in losses.items():
            self.losses.setdefault(key, []).append(value)

    def add_episode(self, ret: float, unstable: bool, terms: dict) -> None:
        self.returns.append(ret)
        self.unstable += int(unstable)
        for t, value in terms.items():
            self.terms.setdefault(t, []).append(value)

    def row(self, bound: float, loss_mean: Callable[[list], float]) -> dict:
        """The row's loss and episode columns: losses averaged over the updates (`loss_mean`),
        returns and reward terms over the episodes finished in the interval."""
        row = {key: loss_mean(values) for key, values in self.losses.items()}
        if self.returns:
            mean = float(np.mean(self.returns))
            row.update(episodes=len(self.returns), unstable_episodes=self.unstable, train_return=mean,
                       train_normalized_return=mean / bound)
            row.update({f"train_{t}": float(np.mean(v)) for t, v in self.terms.items()})
        return row


class Due(NamedTuple):
    """What is due after a step: a metrics row, an evaluation (in that row), a checkpoint."""

    row: bool
    evaluate: bool
    checkpoint: bool


@dataclass
class RunRecord:
    """One run's counters and files while it trains: its frames, metrics.csv, dashboard logger."""

    folder: RunFolder
    metrics: MetricsFile
    bound: float  # U, the return of a perfect episode (normalized return = return / U)
    loss_mean: Callable[[list], float] = running_mean
    logger: object = None  # dashboard logger (muscoord.loggers), None for logger=none
    frames: int = 0
    checked: int = 0  # frames at the last `due`
    start: float = 0.0  # perf_counter() at its frame 0 (a resumed run's wall time carried on)
    last_ckpt_frames: int | None = None
    latest_readable: bool = False  # checkpoint.pt is a good file, kept as .prev by the next save
    interval: Interval = field(default_factory=Interval)
    state: str = TRAINING
    reason: str = ""  # why it failed
    results: dict | None = None
    budgets: tuple = ()  # frames of its full evaluations (checks.budgets)

    @classmethod
    def open(cls, folder: RunFolder, terms, bound: float, resumed: tuple | None, cleanup,
             loss_mean: Callable[[list], float] = running_mean) -> "RunRecord":
        """metrics.csv (cut back to the checkpoint's frame on resume: `resumed` = (frames, wall
        seconds, file name of the checkpoint read)), the dashboard logger (closed by `cleanup`)."""
        record = cls(folder=folder, metrics=MetricsFile(folder.run_dir / METRICS, metric_columns(terms)), bound=bound,
                     loss_mean=loss_mean)
        remove_stale_temps(folder.run_dir)  # this process holds the folder's lock
        folder.write_or_stop(lambda: set_aside_for_extension(folder), "results.json not set aside: ",
                             path=folder.run_dir / RESULTS)
        record.budgets = tuple(budgets(folder.cfg))
        wall = 0.0
        if resumed is not None:
            frames, wall, used = resumed
            record.frames = record.checked = record.last_ckpt_frames = int(frames)
            record.latest_readable = used == CHECKPOINT
            record.metrics.truncate_after(record.frames)
            folder.log.info("resuming %s from frame %d (%s)", folder.run_dir, record.frames, used)
        elif record.metrics.path.exists():
            record.metrics.truncate_after(0)
        record.start = time.perf_counter() - float(wall)
        record.logger = make_logger(folder.cfg, folder.run_dir)
        cleanup.callback(close_logger, record.logger)
        return record

    # the folder's names, read through
    @property
    def seed(self) -> int:
        return self.folder.seed

    @property
    def cfg(self) -> DictConfig:
        return self.folder.cfg

    @property
    def run_dir(self):
        return self.folder.run_dir

    @property
    def log(self) -> logging.Logger:
        return self.folder.log

    @property
    def wall(self) -> float:
        return time.perf_counter() - self.start

    def crossed(self, every: int) -> bool:
        """Whether a multiple of `every` frames lies in (frames at the last `due`, frames now]."""
        return self.frames // every > self.checked // every

    def due(self, stop_requested: bool = False) -> Due:
        """What this step owes (experiment §8 cadence); marks the frames as checked."""
        cfg = self.cfg
        evaluated = self.crossed(int(cfg.eval.interval))
        checkpoint = (self.crossed(int(cfg.checkpoint.interval)) or self.frames >= int(cfg.total_frames)
                      or stop_requested)
        row = evaluated or checkpoint or self.crossed(metrics_interval(cfg))
        self.checked = self.frames
        return Due(row, evaluated, checkpoint)

    def record_losses(self, losses: dict) -> bool:
        """Add one update's losses ({column: float}); a non-finite one fails the run (False)."""
        bad = [key for key, value in losses.items() if not math.isfinite(value)]
        if not bad:
            self.interval.add_losses(losses)
            return True
        kept = f"frame {self.last_ckpt_frames}" if self.last_ckpt_frames is not None else "none"
        self.reason = (f"non-finite {', '.join(bad)} at frame {self.frames}; stopped. Last good checkpoint: {kept} "
                       f"({self.run_dir / CHECKPOINT}), kept unchanged.")
        self.log.error("%s", self.reason)
        self.state, self.results = FAILED, {"error": self.reason}
        return False

    def write_row(self, evaluation: dict | None = None) -> None:
        """metrics.csv's row at this frame (with `evaluation`, an `evaluate` result, when one
        was due), the unstable-episode warning, the dashboard's scalars; the interval restarts."""
        row = {"frames": self.frames, "wall_time_s": round(self.wall, 3),
               "fps": round(self.frames / max(self.wall, 1e-9), 2), **self.interval.row(self.bound, self.loss_mean)}
        if self.interval.unstable:
            self.log.warning("%d training episode(s) ended with an unstable simulation by frame %d "
                             "(terminated, counted in metrics.csv unstable_episodes)", self.interval.unstable,
                             self.frames)
        self.interval = Interval()
        if evaluation is not None:
            row.update({column: evaluation[key] for column, key in EVAL_COLUMNS.items()})
        self.folder.write_or_stop(lambda: self.metrics.append(row), path=self.metrics.path)
        if self.logger is not None:
            for key, value in row.items():
                if key != "frames":
                    self.logger.log_scalar(key, value, step=self.frames)

    def after_frame(self, stop_requested: bool, *, periodic_evaluation, save_checkpoint, budget_evaluation) -> Due:
        """What follows a frame, the same for every learner (experiment §8 cadence): the metrics row
        (with `periodic_evaluation()`, an `evaluate` result, when one is due), the checkpoint
        (`save_checkpoint()`), and at a budget of eval.at_frames below total_frames the full
        evaluation (`budget_evaluation()`, on any frame, a row's or not). Returns what was due."""
        due = self.due(stop_requested)
        if due.row:
            self.write_row(periodic_evaluation() if due.evaluate else None)
        if due.checkpoint:
            save_checkpoint()
        if self.budget_due():
            budget_evaluation()
        return due

    def budget_due(self) -> bool:
        """Whether this frame is a budget of eval.at_frames below total_frames (total_frames's is `finish`)."""
        return self.frames in self.budgets and self.frames < int(self.cfg.total_frames)

    def evaluate_budget(self, policy, eval_env, final_seed: int, results: dict, *, label: str = "",
                        rng_seed: int | None = None) -> None:
        """The full evaluation at this budget into results_at/<frames>.*: training goes on unmoved."""
        results = {**results, "total_frames": self.frames}
        evaluated = full_evaluation(self.folder, policy, eval_env, final_seed, results, start=self.start,
                                    rng_seed=rng_seed)
        write_budget(self.folder, self.frames, evaluated, self.last_ckpt_frames)
        r = evaluated[0]
        if self.logger is not None:
            for key in ("success_rate", "normalized_return_mean"):
                self.logger.log_scalar(f"budget/{key}", r[key], step=self.frames)
        self.log.info("budget %d%s: success %.0f%%, normalized return %.3f ± %.3f over %d episodes "
                      "(%s/%d.json)", self.frames, label, 100 * r["success_rate"], r["normalized_return_mean"],
                      r["normalized_return_std"], r["episodes"], RESULTS_AT, self.frames)

    def stopped(self, signal_name: str) -> str:
        """The one line a signal's stop says (train.log and the console), once the checkpoint is written."""
        return (f"stopped by {signal_name} at frame {self.frames}; checkpoint {self.run_dir / CHECKPOINT} holds "
                f"frame {self.last_ckpt_frames}; run the same command again to resume from there")

    def saved(self) -> None:
        """The learner wrote checkpoint.pt at this frame."""
        self.last_ckpt_frames, self.latest_readable = self.frames, True

    def finish(self, policy, eval_env, final_seed: int, results: dict, *, label: str = "",
               rng_seed: int | None = None) -> dict:
        """`finish_run` for this run; the run is DONE."""
        self.results = finish_run(self.folder, policy, eval_env, final_seed, results, start=self.start,
                                  last_ckpt_frames=self.last_ckpt_frames, logger=self.logger, frames=self.frames,
                                  label=label, rng_seed=rng_seed)
        self.state = DONE
        return self.results


def full_evaluation(folder: RunFolder, policy, eval_env, final_seed: int, results: dict, *, start: float,
                    rng_seed: int | None = None) -> tuple[dict, dict, dict | None]:
    """(results, deterministic result, stochastic result or None): experiment §8's evaluation of
    `policy` on the run's fresh terrains (`final_seed`), eval.final_episodes of them,
    deterministic and, with eval.final_stochastic, sampled. `results`: the run's identity,
    completed here. `rng_seed`: the sampled actions draw from torch's generator seeded so,
    forked, so that training's random streams do not move. On `eval_threads(cfg)` torch threads."""
    cfg = folder.cfg

    def evaluation(deterministic: bool) -> dict:
        eval_env.set_seed(final_seed)
        with torch_threads(eval_threads(cfg)), torch.random.fork_rng(enabled=rng_seed is not None):
            if rng_seed is not None:
                torch.manual_seed(rng_seed)
            return evaluate(policy, eval_env, int(cfg.eval.final_episodes), deterministic=deterministic)

    final = evaluation(deterministic=True)
    results = {**results, **scalars(final)}
    noisy = None
    if cfg.eval.final_stochastic:  # the same terrains, sampled actions: robustness to action noise
        noisy = evaluation(deterministic=False)
        for key in ("success_rate", "normalized_return_mean", "normalized_return_std", "forward_speed_mean"):
            results[f"stochastic_{key}"] = noisy[key]
    results["wall_time_s"] = round(time.perf_counter() - start, 2)
    results["provenance"] = provenance()  # package versions, git revision (of the code that evaluated)
    return results, final, noisy


def write_budget(folder: RunFolder, frames: int, evaluated: tuple, last_ckpt_frames) -> None:
    """results_at/<frames>.episodes.csv, then results_at/<frames>.json, of a `full_evaluation`."""
    results, final, noisy = evaluated
    folder_at = folder.run_dir / RESULTS_AT
    kept = f"(checkpoint.pt holds frame {last_ckpt_frames}): "
    folder.write_or_stop(lambda: folder_at.mkdir(exist_ok=True), f"{RESULTS_AT}/ not made {kept}", path=folder_at)
    folder.write_or_stop(lambda: write_episodes(final, folder_at / f"{frames}.episodes.csv", noisy),
                         f"{RESULTS_AT}/{frames}.episodes.csv not written {kept}")
    folder.write_or_stop(lambda: write_json_atomic(results, folder_at / f"{frames}.json"),
                         f"{RESULTS_AT}/{frames}.json not written {kept}")


def finish_run(folder: RunFolder, policy, eval_env, final_seed: int, results: dict, *, start: float,
               last_ckpt_frames, logger, frames: int, label: str = "", rng_seed: int | None = None) -> dict:
    """The final evaluation (`full_evaluation`) at total_frames: results_at/<frames>.*, then
    episodes.csv, results.json, the logger's final scalars, the log line."""
    run_dir = folder.run_dir
    evaluated = full_evaluation(folder, policy, eval_env, final_seed, results, start=start, rng_seed=rng_seed)
    results, final, noisy = evaluated
    write_budget(folder, frames, evaluated, last_ckpt_frames)
    folder.write_or_stop(lambda: write_episodes(final, run_dir / EPISODES, noisy),
                         f"{EPISODES} not written (checkpoint.pt holds frame {last_ckpt_frames}): ")  # before results.json
    folder.write_or_stop(lambda: write_json_atomic(results, run_dir / RESULTS),
                         f"results.json not written (checkpoint.pt holds frame {last_ckpt_frames}): ")
    if logger is not None:
        for key in ("success_rate", "normalized_return_mean", "normalized_return_std"):
            logger.log_scalar(f"final/{key}", results[key], step=frames)
    folder.log.info("final%s: success %.0f%%, normalized return %.3f ± %.3f over %d episodes", label,
                    100 * results["success_rate"], results["normalized_return_mean"],
                    results["normalized_return_std"], results["episodes"])
    return results


def progress_bar(cfg: DictConfig, total: int, desc: str, initial: int = 0):
    """tqdm over a run's (or a pack's) frames, redrawn once a second on a terminal and once a
    minute into a file or pipe."""
    interval = PROGRESS_SECONDS_TTY if sys.stderr.isatty() else PROGRESS_SECONDS_LOG
    return tqdm(total=total, initial=initial, disable=not cfg.progress, unit="frame", desc=desc,
                dynamic_ncols=True, mininterval=interval)
