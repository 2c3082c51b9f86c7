"""Dashboard loggers (TorchRL's): `logger=wandb | csv | tensorboard | none`.

    logger = make_logger(cfg, run_dir)   # None for logger=none
    logger.log_scalar(name, value, step=frames)
    close_logger(logger)                 # flushes and closes the logger's files

Files in the run folder: wandb/ (offline run), csv/<run_name>/scalars/*.csv,
tensorboard/<run_name>/events.out.tfevents.*. metrics.csv and results.json are written
whichever logger is chosen.
"""

from __future__ import annotations

import importlib.util
import os
import zlib
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from muscoord.config import ConfigError, check_choice

LOGGERS = ("wandb", "csv", "tensorboard", "none")


def check_logger(cfg: DictConfig) -> None:
    """ConfigError for an unknown logger, a bad wandb mode, or a logger whose package is missing."""
    check_choice("logger", cfg.logger.name, LOGGERS)
    if cfg.logger.name == "wandb":
        check_choice("logger.mode", str(cfg.logger.get("mode", "offline")), ("offline", "online"))
    if cfg.logger.name == "tensorboard" and importlib.util.find_spec("tensorboard") is None:
        raise ConfigError("logger=tensorboard needs the tensorboard package, which is not installed: "
                          "pip install tensorboard (or pip install -e '.[dev]'), or pick logger=csv|wandb|none")


def make_logger(cfg: DictConfig, run_dir: Path):
    """TorchRL's WandbLogger (offline unless logger.mode=online), CSVLogger, TensorboardLogger, or None."""
    check_logger(cfg)
    name = cfg.logger.name
    if name == "none":
        return None
    if name == "csv":
        from torchrl.record.loggers import CSVLogger

        return CSVLogger(exp_name=str(cfg.run_name), log_dir=str(run_dir / "csv"))
    if name == "tensorboard":
        from torchrl.record.loggers import TensorboardLogger

        return TensorboardLogger(exp_name=str(cfg.run_name), log_dir=str(run_dir / "tensorboard"))
    from torchrl.record.loggers import WandbLogger

    os.environ.setdefault("WANDB_SILENT", "true")
    return WandbLogger(
        exp_name=str(cfg.run_name),
        offline=str(cfg.logger.get("mode", "offline")) == "offline",
        save_dir=str(run_dir),
        project=str(cfg.logger.project),
        group=str(cfg.run_group),
        # stable across processes, so a resumed run continues the same wandb run
        id=str(cfg.run_name).replace("/", "-") + f"-{zlib.crc32(str(run_dir.resolve()).encode()):08x}",
        resume="allow",
        config=OmegaConf.to_container(cfg, resolve=True),
        log_env_packages=False,
    )


def close_logger(logger) -> None:
    """Flush and close what `logger` holds open: a wandb run (finish), a tensorboard
    SummaryWriter (close), the CSV logger's open files. None does nothing."""
    if logger is None:
        return
    experiment = getattr(logger, "experiment", None)
    if hasattr(experiment, "finish"):  # wandb
        experiment.finish()
    elif hasattr(experiment, "close"):  # tensorboard's SummaryWriter
        experiment.close()
    else:  # TorchRL's CSVExperiment keeps one open file per metric
        files = getattr(experiment, "files", {})
        for f in files.values():
            f.close()
        files.clear()
