"""Where the Hydra config lives and how its groups are read outside Hydra.

`conf/` (beside this package) is the single source of every number of the SPEC.
`make_env` reads the same group files that `python -m runners.train` composes, so
the Python API and the command line build the same env.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"


class ConfigError(ValueError):
    """A bad config value: the message names the value and what is allowed."""


def group_options(group: str) -> list[str]:
    """The names a config group accepts (its yaml files), sorted."""
    folder = CONF_DIR / group
    if not folder.is_dir():
        raise ConfigError(f"no config group {group!r} under {CONF_DIR}")
    names = [p.stem for p in folder.glob("*.yaml")]
    return sorted(names, key=lambda n: (not n.isdigit(), int(n) if n.isdigit() else 0, n))


def load_group(group: str, name: str | int) -> DictConfig:
    """Load `conf/<group>/<name>.yaml`, or raise naming the allowed options."""
    name = str(name)
    allowed = group_options(group)
    if name not in allowed:
        raise ConfigError(f"unknown {group} {name!r}; allowed: {', '.join(allowed)}")
    return OmegaConf.load(CONF_DIR / group / f"{name}.yaml")


def check_choice(what: str, value, allowed) -> None:
    """Raise ConfigError unless `value` is one of `allowed`."""
    if value not in allowed:
        listed = ", ".join(str(a) for a in allowed)
        raise ConfigError(f"unknown {what} {value!r}; allowed: {listed}")


def discount(c_nu, control_hz) -> float:
    """γ = 1 - c_ν / ν_c (SPEC §7): the discount per control period."""
    gamma = 1.0 - float(c_nu) / float(control_hz)
    if not 0.0 < gamma < 1.0:
        raise ConfigError(f"discount 1 - c_nu/freq = {gamma} from c_nu={c_nu}, freq={control_hz}: must lie in (0, 1)")
    return gamma


OmegaConf.register_new_resolver("discount", discount, replace=True)
