"""Where the Hydra config lives and how its groups are read outside Hydra.

`conf/` (the repository's top-level folder, built into the package `muscoord.conf`) is the
single source of every number of the experiment (docs/experiment.md). `make_env` reads the same group files that
`python -m runners.train` composes, so the Python API and the command line build the same env.
"""

from __future__ import annotations

import re
import warnings
from importlib.resources import files
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf


def _conf_dir() -> Path:
    """The folder of the package `muscoord.conf`, found through importlib.resources.

    pyproject.toml maps it to the top-level conf/: an editable install gives the checkout's
    conf/, a wheel or `pip install .` gives site-packages/muscoord/conf/. Hydra needs a real
    folder; a zipped install (zipimport) has none, so this returns the path inside the zip,
    which does not exist: `group_options` then says so and Hydra reports a missing primary
    config directory. Install muscoord unzipped (`pip install .` always does).
    """
    try:
        conf = files("muscoord.conf")
    except ModuleNotFoundError:
        # an editable install made before conf/ became the package muscoord.conf: the
        # checkout's conf/ is beside this package; `pip install -e .` again makes it explicit
        checkout_conf = Path(__file__).resolve().parent.parent / "conf"
        if (checkout_conf / "config.yaml").is_file():
            return checkout_conf
        raise SystemExit("muscoord: the package muscoord.conf (the Hydra configs) is not installed; "
                         "reinstall with `python -m pip install -e .` from the checkout") from None
    return conf.resolve() if isinstance(conf, Path) else Path(str(conf))


CONF_DIR = _conf_dir()

# conf/hydra/launcher/joblib.yaml (and the submitit ones) bear the names of the launcher
# plugins' own schemas, which Hydra 1.3 validates them against, as intended, while warning
# in every process that composes them (joblib's workers too, which import this module
# before they compose) that a Hydra this project does not allow (hydra-core<1.4) will stop.
warnings.filterwarnings("ignore", message=r"\s*'hydra/launcher/\w+' is validated against ConfigStore schema",
                        category=UserWarning)


class ConfigError(ValueError):
    """A bad config value: the message names the value and what is allowed."""


def group_options(group: str) -> list[str]:
    """The names a config group accepts (its yaml files), sorted."""
    if not CONF_DIR.is_dir():
        raise ConfigError(f"config folder {CONF_DIR} is not a directory (a zipped install?); "
                          "install muscoord unzipped: pip install .")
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


SIM_HZ = 600  # the study's simulation rate ν_s (conf/task/*.yaml sim_hz)


def divisors(n: int) -> list[int]:
    return [d for d in range(1, n + 1) if n % d == 0]


def frequency_error(control_hz, sim_hz: int = SIM_HZ) -> ConfigError:
    """The one-line error for a control frequency that is not a divisor of sim_hz."""
    allowed = ", ".join(str(d) for d in divisors(sim_hz) if d <= 100)
    return ConfigError(f"freq {control_hz!r} Hz does not divide the {sim_hz} Hz simulation rate; "
                       f"allowed (Hz): {allowed}, ...")


def check_control_hz(control_hz, sim_hz: int = SIM_HZ) -> int:
    """Return control_hz as an int, or raise naming the frequencies that divide sim_hz."""
    ok = isinstance(control_hz, (int, np.integer)) or (
        isinstance(control_hz, float) and control_hz.is_integer()
    )
    if not ok or isinstance(control_hz, bool) or control_hz <= 0 or sim_hz % int(control_hz):
        raise frequency_error(control_hz, sim_hz)
    return int(control_hz)


def check_condition(task: DictConfig, obs_name) -> str:
    """obs_name as a str, or raise naming the observation conditions the task defines
    (task.observation_conditions: the biped has nominal and substituted only)."""
    allowed = [str(c) for c in task.observation_conditions]
    if str(obs_name) not in allowed:
        raise ConfigError(f"observation condition {str(obs_name)!r} is not defined for the {task.name}; "
                          f"allowed: {', '.join(allowed)}")
    return str(obs_name)


DEVICE_NAME = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


def check_device_name(name) -> str:
    """`device` as a str, or raise naming the allowed forms (auto, cpu, cuda, cuda:<index>).
    Whether a cuda device is present is muscoord.checks.resolve_device's question, asked on
    the machine that runs the job."""
    if not DEVICE_NAME.match(str(name)):
        raise ConfigError(f"unknown device {str(name)!r}; allowed: auto, cpu, cuda, cuda:<index>")
    return str(name)


def discount(c_nu, control_hz) -> float:
    """γ = 1 - c_ν / ν_c (experiment §7): the discount per control period."""
    if isinstance(control_hz, bool) or not isinstance(control_hz, (int, float)) or control_hz <= 0:
        raise frequency_error(control_hz)  # freq=0 or a negative one, before a division by it
    gamma = 1.0 - float(c_nu) / float(control_hz)
    if not 0.0 < gamma < 1.0:
        raise ConfigError(f"discount 1 - c_nu/freq = {gamma} from c_nu={c_nu}, freq={control_hz}: must lie in (0, 1)")
    return gamma


OmegaConf.register_new_resolver("discount", discount, replace=True)
