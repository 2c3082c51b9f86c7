"""Seeds -> a pack's members: their configs and folders (no torch: the grid planner imports it).

    command_line_seeds(cfg, {"seeds"})          -> [0, 1, 2] (runners.train's seeds=[...]), None solo
    pack_folders(Path(".../mc/seed0"), [0, 1])  -> (.../mc/seeds0-1, [.../mc/seed0, .../mc/seed1])
    member_config(cfg, 1)                       -> the config of seed 1's solo run

A member of a pack is exactly the solo run of its seed: its own config (seed=s, no seeds
list) in its own folder, so a grid's progress reads off the disk per seed.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf, open_dict

from muscoord.config import ConfigError

SOLO_FOLDER = re.compile(r"^seed\d+$")  # the last part of the default run dir (conf/config.yaml)


def check_seeds(seeds) -> list[int]:
    """The seeds of a pack as a list of ints, or ConfigError: non-empty, integers >= 0, no repeats."""
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise ConfigError(f"seeds must be a list of integers, got {seeds!r}")
    seeds = list(seeds)
    if not seeds:
        raise ConfigError("seeds is empty: a pack needs at least one seed")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise ConfigError(f"seed {s!r} in seeds={seeds}: each seed must be an integer >= 0")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds={seeds} repeats a seed: each member of a pack needs its own")
    return [int(s) for s in seeds]


def member_config(cfg: DictConfig, seed: int) -> DictConfig:
    """The config of seed `seed`'s solo run: cfg with seed=seed and no seeds list."""
    out = cfg.copy()
    with open_dict(out):
        out.seed = int(seed)
        if "seeds" in out:
            out.seeds = None
    return out


def check_pack(cfg: DictConfig, seeds, run_dirs) -> tuple[list[int], list[Path]]:
    """The seeds and folders of a pack, or ConfigError naming what is wrong."""
    seeds = check_seeds(seeds)
    run_dirs = [Path(d) for d in run_dirs]
    if len(run_dirs) != len(seeds):
        raise ConfigError(f"{len(seeds)} seeds {seeds} but {len(run_dirs)} run folders: give one folder per seed")
    resolved = [d.resolve() for d in run_dirs]
    if len(set(resolved)) != len(resolved):
        raise ConfigError(f"run folders {[str(d) for d in run_dirs]} repeat a folder: each member needs its own")
    if int(cfg.num_envs) != 1:
        raise ConfigError(f"num_envs={cfg.num_envs}: training runs one env per seed (one update right after each "
                          f"env step, experiment §7); to step more envs, train more seeds together: seeds=[0,1,2,3,4]")
    return seeds, run_dirs


def override_key(override: str) -> str:
    """The key a command-line override sets: `seed=3`, `+seed=3` and `~seed` all name seed."""
    return override.split("=", 1)[0].lstrip("+~")


def override_keys(overrides) -> set[str]:
    """The keys a job's overrides set (Hydra's hydra.overrides.task): command_line_seeds's second argument."""
    return {override_key(o) for o in overrides}


def command_line_seeds(cfg: DictConfig, override_keys) -> list[int] | None:
    """The seeds of `seeds=[...]` (runners.train), None for a solo run (seeds: null), or
    ConfigError: a bad list (empty, repeated, not integers) or seeds together with `seed=`."""
    seeds = cfg.get("seeds", None)
    if seeds is None:
        return None
    if "seed" in override_keys:
        raise ConfigError(f"seeds={_plain(seeds)} and seed={cfg.seed} given together: a pack trains the seeds of "
                          f"seeds=[...], a solo run the one of seed=N; give one of them")
    return check_seeds(_plain(seeds))


def _plain(value):
    return OmegaConf.to_container(value) if OmegaConf.is_config(value) else value


def pack_folders(run_dir: Path, seeds: list[int]) -> tuple[Path, list[Path]]:
    """(the pack's own folder, each member's folder) for Hydra's run dir.

    The default layout (a run dir .../seed<s>, conf/config.yaml, and every grid's): the
    members in the solo folders beside it, .../seed<s_k>, the pack's record (Hydra's files,
    pack.log) in .../seeds<s_0>-<s_1>-... Any other run dir (hydra.run.dir=outputs/expA):
    everything inside it, <run dir>/seed<s_k> and <run dir>/seeds<s_0>-..., so two packs
    given two folders never share a member folder.
    """
    run_dir = Path(run_dir)
    parent = run_dir.parent if SOLO_FOLDER.match(run_dir.name) else run_dir
    return parent / ("seeds" + "-".join(str(s) for s in seeds)), [parent / f"seed{s}" for s in seeds]
