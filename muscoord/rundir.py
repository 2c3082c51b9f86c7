"""The run folder's contract, written once for every learner.

A run folder (one seed's run; a pack member's is the same) holds:

    config.yaml         the resolved config, plus `provenance` (package versions, git revision)
    metrics.csv         a row every metrics_interval frames (muscoord.bookkeeping)
    checkpoint.pt       atomic; checkpoint.prev.pt the one before it (muscoord.checkpoint)
    episodes.csv        the final evaluation per episode, written just before results.json
    results.json        the final evaluation: present means the run is complete at its total_frames
    results_at/         <frames>.json and <frames>.episodes.csv: the same full evaluation at every budget of
                        eval.at_frames and at total_frames (kept when a run is extended to a larger budget)
    train.log           this run's log lines only
    precision.json      the precision it trains in and why, from its first start: a resume keeps it
                        (muscoord.learners.precision)
    run.lock            held by the live process training it (muscoord.runlock)

What happens to a folder, in order (muscoord.train drives it):
1. `finished_run` looks without writing: a folder of another config is refused (the keys
   named), a complete run's results are returned;
2. `claim` makes and locks each folder, attaches its train.log and, on a ConfigError raised
   while it is held, removes again a folder that this call made and that has no config.yaml;
3. the learner writes config.yaml (`write_config`) once everything is built, trains, and
   ends with `bookkeeping.finish_run`;
4. every write goes through `write_or_stop`: a full disk or an unwritable file is a one-line
   TrainingError, never a traceback.
"""

from __future__ import annotations

import contextvars
import json
import logging
import os
import shutil
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from omegaconf import DictConfig, OmegaConf

from muscoord.checkpoint import CheckpointError, load_checkpoint, write_atomic, write_error
from muscoord.config import ConfigError
from muscoord.evaluation import EPISODES_FILE
from muscoord.provenance import provenance
from muscoord.runlock import LOCK, RunLock, not_writable

CONFIG, CHECKPOINT, METRICS, RESULTS, TRAIN_LOG = "config.yaml", "checkpoint.pt", "metrics.csv", "results.json", "train.log"
RESULTS_AT = "results_at"  # <frames>.json, <frames>.episodes.csv
EPISODES = EPISODES_FILE
# Every run logs as a member of a pack (a solo run is a pack of one): the pack's own lines under
# RUN_LOG, member s's under RUN_LOG.seed<s>.
RUN_LOG = "muscoord.pack"
log = logging.getLogger(RUN_LOG)

# Keys a run may change on resume: they do not change what is learnt.
RESUMABLE_KEYS = ("resume", "progress", "device", "logger", "eval.final_episodes", "eval.final_stochastic", "hydra",
                  "eval.num_threads",  # torch threads of the evaluations: their last digits, not what is learnt
                  # how the update is computed, not what: same maths up to rounding
                  "algo.fast_loss", "algo.fused_adam", "algo.num_threads", "algo.compile",
                  "algo.compile_mode", "algo.cudagraphs", "algo.cuda_graphs",
                  # package versions and git revision of the code (muscoord.provenance): recorded, not compared
                  "provenance",
                  # how often metrics.csv gets a row, and the pack a run trained in: not what it learns
                  "metrics_interval", "seeds",
                  # the budget: a run goes on to a larger one (an extension), its evaluations at others
                  "total_frames", "eval.at_frames")


class TrainingError(RuntimeError):
    """The run stopped; the message says why and which checkpoint was kept."""


# ---------------------------------------------------------------------------- reading a folder
def comparable(cfg) -> dict:
    """The resolved config without RESUMABLE_KEYS: what must match for a run to go on."""
    data = OmegaConf.to_container(cfg, resolve=True)
    for key in RESUMABLE_KEYS:
        parts = key.split(".")
        node = data
        for part in parts[:-1]:
            node = node.get(part, {})
        node.pop(parts[-1], None)
    return data


def differences(a, b, prefix="") -> list[str]:
    """'key: saved -> now' for every dotted key where nested dicts a and b differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            out += differences(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [] if a == b else [f"{prefix[:-1]}: {a!r} -> {b!r}"]


def finished_run(cfg: DictConfig, run_dir: Path) -> dict | None:
    """A read-only look at a folder: refuse one that holds another config (or any run, with
    resume=never); return the results of a complete run; None for a run to start or go on."""
    config_path = run_dir / CONFIG
    if not config_path.exists():
        return None
    if cfg.resume == "never":
        raise ConfigError(f"{run_dir} already holds a run and resume=never; pick another hydra.run.dir")
    try:
        saved = OmegaConf.load(config_path)
    except Exception as err:  # not YAML, or not readable
        raise ConfigError(f"{config_path} cannot be read ({type(err).__name__}: {err}); "
                          f"move the folder aside or pick another hydra.run.dir") from None
    diff = differences(comparable(saved), comparable(cfg))
    learners = [str(c.get("algo", {}).get("name", None) or "sac") for c in (saved, cfg)]
    if diff and learners[0] != learners[1]:
        raise ConfigError(
            f"{run_dir} holds a run with a different config, another learner (algo={learners[0]}; this config "
            f"is algo={learners[1]}); refusing to resume it. Differences (saved -> now): {'; '.join(diff)}. Use another hydra.run.dir.")
    if diff:
        raise ConfigError(
            f"{run_dir} holds a run with a different config; refusing to resume it. "
            f"Differences (saved -> now): {'; '.join(diff)}. Use another hydra.run.dir."
        )
    total = int(cfg.total_frames)
    results_path = run_dir / RESULTS
    if results_path.exists():
        try:
            results = json.loads(results_path.read_text())
            done = int(results.get("total_frames", saved.get("total_frames", total)))  # an older one: its config's
        except (OSError, ValueError, TypeError, AttributeError) as err:
            raise ConfigError(f"{results_path} cannot be read ({err}); remove it to run the final "
                              f"evaluation again from the last checkpoint") from None
        if done == total:
            log.info("%s is complete (results.json present): nothing to do", run_dir)
            return results
        if done > total:
            raise lower_budget(run_dir, total, done, RESULTS)
        return None  # an extension: it goes on from its final checkpoint
    if total < int(saved.get("total_frames", total)):  # a smaller budget than planned: not below what is done
        done = frames_done(run_dir)
        if done is not None and done > total:
            raise lower_budget(run_dir, total, done, CHECKPOINT)
    return None


def lower_budget(run_dir: Path, total: int, done: int, where: str) -> ConfigError:
    return ConfigError(f"total_frames={total} is below the {done} frames {run_dir} has trained ({where}); a run "
                       f"cannot shrink: give total_frames>={done} (its evaluations at smaller budgets are in "
                       f"{RESULTS_AT}/, see eval.at_frames) or another hydra.run.dir")


def frames_done(run_dir: Path) -> int | None:
    """The frame of the folder's newest readable checkpoint (None without one); read-only."""
    try:
        loaded = load_checkpoint(run_dir / CHECKPOINT, ("frames",), map_location="cpu")
    except CheckpointError:
        return None
    return None if loaded is None else int(loaded[0]["frames"])


def set_aside_for_extension(folder: "RunFolder") -> None:
    """A complete run going on to a larger total_frames: its results.json (kept, with its
    episodes.csv, as results_at/<frames>.*) leaves, so the folder does not read complete
    while it trains."""
    run_dir, path = folder.run_dir, folder.run_dir / RESULTS
    if not path.exists():
        return
    done = int(json.loads(path.read_text())["total_frames"])
    kept = run_dir / RESULTS_AT / f"{done}.json"
    (run_dir / RESULTS_AT).mkdir(exist_ok=True)
    if not kept.exists():  # a run of an older muscoord, without results_at/
        os.replace(path, kept)
        if (run_dir / EPISODES).exists():
            os.replace(run_dir / EPISODES, run_dir / RESULTS_AT / f"{done}.episodes.csv")
    else:
        path.unlink()
        (run_dir / EPISODES).unlink(missing_ok=True)
    folder.log.info("extending %s from %d to %d frames (%s kept as %s)", run_dir, done, int(folder.cfg.total_frames),
                    RESULTS, kept.relative_to(run_dir))


def remove_if_empty(run_dir: Path) -> None:
    try:
        Path(run_dir).rmdir()  # only an empty folder: one that Hydra made for this command
    except OSError:
        pass


def check_writable(run_dir: Path) -> None:
    """ConfigError naming the folder when files cannot be made in it (read-only, immutable)."""
    probe = run_dir / f".write-probe-{os.getpid()}"
    try:
        probe.touch()
        probe.unlink()
    except OSError as err:
        raise not_writable(run_dir, err) from None


# ---------------------------------------------------------------------------- writing
def write_json_atomic(data: dict, path: Path) -> None:
    """JSON via a per-process temp file, fsync, rename; a full disk raises DiskFullError."""
    text = (json.dumps(data, indent=2) + "\n").encode()
    write_atomic(Path(path), lambda f: f.write(text))


def write_or_stop(write: Callable[[], None], prefix: str = "", path: Path | None = None, *,
                  log_to: logging.Logger | None = None, names: str = "") -> None:
    """Run a file write; a full disk or an unwritable file stops the run with a one-line
    TrainingError (also in train.log) instead of a traceback. `path`: the file a plain
    write (not one of muscoord.checkpoint's) goes to, named in the error of an OSError;
    `log_to`: the logger of the error line (a member's); `names`: what the raised message
    starts with (a pack member's "seed <s>: ")."""
    try:
        try:
            write()
        except OSError as err:
            if path is None:
                raise
            raise write_error(path, err) from None
    except CheckpointError as err:
        (log_to or log).error("%s%s", prefix, err)
        raise TrainingError(f"{names}{prefix}{err}") from None


# ---------------------------------------------------------------------------- a claimed folder
@dataclass
class RunFolder:
    """One run's folder while this process holds it: its seed, config and logger."""

    seed: int
    cfg: DictConfig
    run_dir: Path
    log: logging.Logger
    fresh: bool  # the folder held nothing before this call (removed again on a ConfigError)
    alone: bool = False  # the only run trained by this call: no seed named in its errors
    results: dict | None = None  # a run its lock's last holder finished meanwhile

    @property
    def names(self) -> str:
        """What its errors start with: "seed <s>: " in a pack of several, "" alone."""
        return "" if self.alone else f"seed {self.seed}: "

    def write_or_stop(self, write, prefix: str = "", path: Path | None = None) -> None:
        """`write_or_stop` for a file of this run: the error in its log, its name first."""
        write_or_stop(write, prefix, path, log_to=self.log, names=self.names)

    def write_config(self) -> None:
        """config.yaml (the resolved config and provenance), once: a resumed run keeps its own."""
        path = self.run_dir / CONFIG
        if path.exists():
            return
        saved = {**OmegaConf.to_container(self.cfg, resolve=True), "provenance": provenance()}
        text = OmegaConf.to_yaml(OmegaConf.create(saved)).encode()
        self.write_or_stop(lambda: write_atomic(path, lambda f: f.write(text)))


@contextmanager
def claim(todo):
    """Make and lock the folder of every (seed, config, folder) in `todo`; yield
    ([RunFolder] of the runs to train, {seed: results} of runs finished meanwhile, an
    ExitStack closed when the block ends). FolderInUse names a live holder. A ConfigError
    raised in the block removes the folders this call made that hold no config.yaml."""
    folders: list[RunFolder] = []
    try:
        with ExitStack() as cleanup:
            done = {}
            for seed, cfg, run_dir in todo:
                run_dir = Path(run_dir)
                fresh = not run_dir.exists() or {p.name for p in run_dir.iterdir()} <= {LOCK}
                try:
                    run_dir.mkdir(parents=True, exist_ok=True)
                except PermissionError as err:
                    raise not_writable(run_dir, err) from None
                lock = cleanup.enter_context(RunLock(run_dir))
                folder = RunFolder(seed=seed, cfg=cfg, run_dir=run_dir, fresh=fresh,
                                   log=logging.getLogger(f"{RUN_LOG}.seed{seed}"))
                folders.append(folder)
                results = finished_run(cfg, run_dir)  # finished by the lock's last holder meanwhile
                if results is not None:
                    done[seed] = results
                    continue
                check_writable(run_dir)
                attach_log(folder, cleanup)
                with working_for(folder):
                    lock.log_takeover()
            training = [f for f in folders if f.seed not in done]
            for f in training:
                f.alone = len(training) == 1
            yield training, done, cleanup
    except ConfigError:
        for f in folders:
            if f.fresh and not (f.run_dir / CONFIG).exists():
                shutil.rmtree(f.run_dir, ignore_errors=True)
        raise


# ---------------------------------------------------------------------------- train.log
_WORKING_FOR = contextvars.ContextVar("muscoord_run_seed", default=None)


@contextmanager
def working_for(folder: RunFolder):
    """Lines the library logs in this block (checkpoint fallbacks, metrics repairs, lock
    takeovers) go to this run's train.log."""
    token = _WORKING_FOR.set(folder.seed)
    try:
        yield
    finally:
        _WORKING_FOR.reset(token)


class _RunLines(logging.Filter):
    """Admit run `seed`'s own logger, library lines logged while working for it, and
    process-wide ones (logged while working for no run: e.g. a signal received)."""

    def __init__(self, seed: int):
        super().__init__()
        self.seed, self.own = seed, f"{RUN_LOG}.seed{seed}"

    def filter(self, record: logging.LogRecord) -> bool:
        if record.name == self.own:
            return True
        if record.name == RUN_LOG or record.name.startswith(RUN_LOG + "."):
            return False  # the pack's own lines, or another member's
        return _WORKING_FOR.get() in (self.seed, None)


def attach_log(folder: RunFolder, cleanup: ExitStack) -> None:
    """<run_dir>/train.log for this run's lines only (a handler on "muscoord", filtered);
    a warning, and the console only, when the file cannot be opened."""
    muscoord = logging.getLogger("muscoord")
    muscoord.setLevel(logging.INFO)
    try:
        handler = logging.FileHandler(folder.run_dir / TRAIN_LOG)
    except OSError as err:
        folder.log.warning("cannot write %s/%s (%s): log lines go to the console only",
                           folder.run_dir, TRAIN_LOG, err.strerror)
        return
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    handler.addFilter(_RunLines(folder.seed))
    muscoord.addHandler(handler)
    cleanup.callback(handler.close)
    cleanup.callback(muscoord.removeHandler, handler)
