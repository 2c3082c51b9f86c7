"""Train one policy: `python -m runners.train controller=mc obs=delayed freq=5 seed=3`.

Hydra composes conf/config.yaml; the run folder is
outputs/runs/<task>/<obs>/<freq>hz/<controller>/seed<seed> (multirun:
outputs/sweeps/...). Starting the same command again resumes from the folder's last
checkpoint (resume=auto), or skips a finished run.

`seeds=[0,1,2,3,4]` trains those seeds together in one process (muscoord.learners.packed):
each member in its solo folder .../seed<s>, Hydra's record and pack.log in
.../seeds0-1-2-3-4 (with another hydra.run.dir, inside it: <run dir>/seed<s>,
<run dir>/seeds0-1-2-3-4; muscoord.packing.pack_folders). A solo run is a pack of one:
either way one update right after each env step (docs/experiment.md §7). Everything else is muscoord.train.

Exit codes (every failure is one line on stderr, `error: ...`):
    0    finished, or skipped (the folder already holds the finished run)
    1    the run failed: a NaN loss stopped it (the last good checkpoint kept), or a file
         could not be written (e.g. no space left on device); a pack: a member stopped so
         (the others finished)
    2    refused at start: a bad config value or a mistyped key (`total_frame=100`, named with
         the closest key there is), a folder holding another config (or any run
         with resume=never), a folder that is not writable; a rejected config leaves no folder.
         A multirun (-m): every job checked before the first starts (hydra_plugins/
         muscoord_sweeper), one line per refused job, nothing written
    3    the folder is in use by another live process (host, pid and since when are named)
    128+N  stopped by signal N after writing a checkpoint (one line, `stopped: ...`):
         SIGTERM 143, SIGINT (Ctrl-C) 130, SIGUSR2 140; the same command resumes from that
         frame (muscoord.stopping)
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf, open_dict

# Only what checks a config is imported here: torch, TorchRL, MuJoCo and the learners
# (muscoord.train, ~5 s) load in `main` once the config's values have passed `validate`, so
# that a bad value is refused in about a second.
from muscoord.checks import LEGACY_LEARNER_KEYS, legacy_key_refusal, unknown_key, validate
from muscoord.config import CONF_DIR, ConfigError, check_choice, group_options
from muscoord.packing import command_line_seeds, override_keys, pack_folders
from muscoord.runlock import FolderInUse
from muscoord.stopping import RunStopped

EXIT_FAILED, EXIT_REFUSED, EXIT_IN_USE = 1, 2, 3


def torch_threads(launcher) -> int:
    """Threads per run: the cores divided among parallel joblib jobs, a submitit task's
    cpus_per_task, or every core for a single run."""
    cores = os.cpu_count() or 1
    if launcher.get("n_jobs") not in (None, -1):
        return max(1, cores // int(launcher.n_jobs))
    if launcher.get("cpus_per_task"):
        return int(launcher.cpus_per_task)
    return cores


def write_hydra_copy(cfg: DictConfig, run_dir: Path) -> None:
    """Hydra's own record of this launch in <run_dir>/.hydra/ (config.yaml as composed,
    hydra.yaml, overrides.yaml), written only once the run is accepted: Hydra's
    `output_subdir` is off (conf/config.yaml), as it would write before any check."""
    hydra_cfg = HydraConfig.get()
    folder = run_dir / ".hydra"
    folder.mkdir(exist_ok=True)
    (folder / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    (folder / "hydra.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create({"hydra": hydra_cfg})))
    (folder / "overrides.yaml").write_text(OmegaConf.to_yaml(hydra_cfg.overrides.task))


def train_pack(cfg: DictConfig, seeds: list[int], run_dir: Path) -> tuple[list[Path], list[dict]]:
    """(member folders, results) of the pack of `seeds`: members in the folders of
    `pack_folders` (Hydra's run dir, when it is a solo folder, removed when empty); once the pack is
    accepted, Hydra's record and pack.log (every member's lines) in .../seeds<s_0>-<s_1>-..."""
    from muscoord import train

    pack_dir, member_dirs = pack_folders(run_dir, seeds)
    handlers = []

    def accept():
        pack_dir.mkdir(parents=True, exist_ok=True)
        write_hydra_copy(cfg, pack_dir)
        handler = logging.FileHandler(pack_dir / "pack.log")
        handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
        logging.getLogger("muscoord").addHandler(handler)
        handlers.append(handler)

    try:
        return member_dirs, train.run(cfg, member_dirs, seeds, on_accept=accept)
    finally:
        for handler in handlers:
            logging.getLogger("muscoord").removeHandler(handler)
            handler.close()
        remove_if_empty(run_dir)


def remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()  # only an empty folder: the one Hydra made before any check
    except OSError:
        pass


def refuse_legacy_keys(argv) -> None:
    """The TorchRL SACLoss learner's options (no longer keys of conf/algo/sac.yaml) refused in
    one line before Hydra composes, instead of Hydra's 'Key ... is not in struct'."""
    for arg in argv:
        key, _, value = arg.lstrip("+~").partition("=")
        if key.startswith("algo.") and key[5:] in LEGACY_LEARNER_KEYS:
            print(f"error: {legacy_key_refusal(key[5:], value)}", file=sys.stderr)
            sys.exit(EXIT_REFUSED)


# Hydra's groups with options in conf/ too, and Hydra's own options of each
HYDRA_GROUPS = {"hydra/launcher": ["basic"], "hydra/sweeper": ["basic"]}


def refuse_unknown_options(argv) -> None:
    """`controller=xyz`, `controller=null`, `~controller`: one line naming the group's options,
    before Hydra composes (Hydra's own answer is a dozen lines or a traceback, exit code 1).
    A sweep's values (`controller=mc,xyz`) are the sweeper's to check; of Hydra's groups,
    hydra/launcher and hydra/sweeper are checked here. `cell` and `experiment` default to
    none (conf/config.yaml)."""
    optional = {key for entry in OmegaConf.load(CONF_DIR / "config.yaml").defaults if isinstance(entry, DictConfig)
                for key, value in entry.items() if value is None}
    for arg in argv:
        key, eq, value = arg.lstrip("+~").partition("=")
        ours = "/" not in key and "@" not in key and key != "hydra" and (CONF_DIR / key).is_dir()
        if not (ours or key in HYDRA_GROUPS) or any(c in value for c in ",()"):
            continue
        allowed = group_options(key) + HYDRA_GROUPS.get(key, [])
        options = ", ".join(allowed)
        try:
            if arg.startswith("~") and key not in optional:
                raise ConfigError(f"{arg}: every run needs a {key}, one of: {options}")
            if eq and value == "null":
                raise ConfigError(f"{key}=null: leave {key} out for none (its default)" if key in optional
                                  else f"{key}=null: every run needs a {key}, one of: {options}")
            if eq:
                check_choice(key, value, allowed)
        except ConfigError as err:
            print(f"error: {err}", file=sys.stderr)
            sys.exit(EXIT_REFUSED)


def refuse_unknown_keys(argv) -> None:
    """`total_frame=100`, `eval.interva=5`, `algo.lr_x=1`: one line naming the key and the
    closest one there is (muscoord.checks.unknown_key), exit code 2, before Hydra composes
    (Hydra's own answer is five lines and exit code 1, the code of a failed run). The keys
    are looked up in the config of the command line's groups (controller=fi, experiment=...),
    composed once here (~0.2 s, no torch); a key under a group that a sweep varies (`-m
    controller=mc,fi`, or an experiment's hydra.sweeper.params) is left to the sweeper's check
    of each job, and `+key=value` (Hydra's append), `~key` and hydra.* to Hydra."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import OverrideType
    from hydra.errors import HydraException

    items = [a for a in argv if "=" in a and not a.startswith("-")]
    try:
        overrides = OverridesParser.create().parse_overrides(items)
    except HydraException:
        return  # a line Hydra cannot parse: its own message says where
    group = lambda key: "/" in key or (CONF_DIR / key).is_dir()  # noqa: E731
    keys, kept, swept = [], [], set()
    for o in overrides:
        if o.is_hydra_override():
            continue
        if group(o.key_or_group):
            if o.is_sweep_override():
                swept.add(o.key_or_group)
            else:
                kept.append(o.input_line)
        elif o.type == OverrideType.CHANGE and o.package is None:
            keys.append((o.key_or_group, o.input_line))
        elif not o.is_sweep_override():
            kept.append(o.input_line)  # +key=..., ~key: they shape the config the keys are looked up in
    if not keys:
        return
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose("config", overrides=kept, return_hydra_config=True)
    except Exception:  # noqa: BLE001 - whatever stops this composition, Hydra's own will say it
        return
    params = cfg.hydra.sweeper.get("params") or {}
    swept |= {str(k) for k in params if group(str(k))}
    with open_dict(cfg):
        del cfg["hydra"]
    for key, line in keys:
        if key.split(".")[0] in swept:
            continue
        why = unknown_key(cfg, key)
        if why:
            add = f"+{line} adds it; " if why.startswith("no key") else ""
            print(f"error: {line}: {why} ({add}python -m runners.train --cfg job lists every key)", file=sys.stderr)
            sys.exit(EXIT_REFUSED)


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def main(cfg: DictConfig) -> float:
    hydra_cfg = HydraConfig.get()
    run_dir = Path(hydra_cfg.runtime.output_dir)
    try:  # the seeds and the config's own values, before the learners load
        seeds = command_line_seeds(cfg, override_keys(hydra_cfg.overrides.task))
        validate(cfg)  # muscoord.train validates every member again, beside its folder's checks
    except ConfigError as err:
        remove_if_empty(run_dir)
        print(f"error: {err}", file=sys.stderr)
        sys.exit(EXIT_REFUSED)
    import torch

    from muscoord import train
    from muscoord.rundir import TrainingError

    torch.set_num_threads(torch_threads(hydra_cfg.launcher))
    try:
        if seeds is None:
            run_dirs = [run_dir]
            results = [train.run_one(cfg, run_dir, on_accept=lambda: write_hydra_copy(cfg, run_dir))]
        else:
            run_dirs, results = train_pack(cfg, seeds, run_dir)
    except RunStopped as stop:
        print(f"stopped: {stop}", file=sys.stderr)
        sys.exit(stop.exit_code)
    except FolderInUse as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(EXIT_IN_USE)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(EXIT_REFUSED)
    except TrainingError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(EXIT_FAILED)
    except OSError as err:  # a file of the run could not be read or written
        print(f"error: {run_dir}: {err}", file=sys.stderr)
        sys.exit(EXIT_FAILED)
    for folder, result in zip(run_dirs, results):
        print(f"{folder}: success {100 * result['success_rate']:.0f}%, normalized return "
              f"{result['normalized_return_mean']:.3f} ± {result['normalized_return_std']:.3f}")
    return sum(float(r["normalized_return_mean"]) for r in results) / len(results)


def register_sweeper() -> None:
    """Make conf/config.yaml's sweeper (hydra/sweeper=checked) known to Hydra. Hydra finds
    plugins by walking the namespace package hydra_plugins, which an editable install's
    import hook (pip install -e) hides from it; a registered class is found either way.
    Hydra's scan comes first: it re-runs the modules it walks (BasicSweeper's among them),
    and a class defined on the module before a re-run would no longer be its subclass."""
    from hydra.core.plugins import Plugins

    plugins = Plugins.instance()  # scans
    from hydra_plugins.muscoord_sweeper.checked_sweeper import CheckedSweeper

    plugins.register(CheckedSweeper)


if __name__ == "__main__":
    refuse_legacy_keys(sys.argv[1:])
    refuse_unknown_options(sys.argv[1:])
    refuse_unknown_keys(sys.argv[1:])
    register_sweeper()
    main()
