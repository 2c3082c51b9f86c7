"""A run's config checked before anything is built: `validate`, `resolve_device`, `identity`.

Every learner's run goes through `validate` first (muscoord.train), so a bad value is a
one-line ConfigError naming it and the allowed ones, before any folder is made.
"""

from __future__ import annotations

import difflib

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import InterpolationResolutionError

from muscoord.config import ConfigError, check_choice, check_condition, check_control_hz, check_device_name
from muscoord.loggers import check_logger

PRECISIONS = ("fp32", "bf16", "auto")  # algo.precision of the packed learner's matmuls (auto: muscoord.hardware)
METRICS_INTERVAL = 50  # frames per metrics.csv row when a config has no metrics_interval
# algo keys of the TorchRL SACLoss learner (muscoord/bench/torchrl_sac.py, the bench's reference)
# that no training run has: any value but these is refused in one line.
LEGACY_LEARNER_KEYS = {"fast_loss": False, "compile": False, "compile_mode": None, "cudagraphs": False,
                       "fused_adam": True}
# what the packed learner has instead, named in the refusal
PACKED_COUNTERPARTS = {"cudagraphs": "algo.cuda_graphs (the packed update's CUDA graphs, on by default with device=cuda)"}


def legacy_key_refusal(key: str, value) -> str:
    """The one line refusing algo.<key> (a key of LEGACY_LEARNER_KEYS) set to `value`."""
    own = f"; the packed learner's own: {PACKED_COUNTERPARTS[key]}" if key in PACKED_COUNTERPARTS else ""
    return (f"algo.{key}={value}: runs train with the packed learner (muscoord/packed_sac.py), which has no {key}; "
            f"it configures the TorchRL SACLoss reference of `python -m runners.bench train` only. Drop algo.{key}{own}")


def unknown_key(cfg: DictConfig, key: str) -> str | None:
    """None when the dotted `key` names a key of the composed `cfg` (its hydra node left out);
    else why not, in one line naming the closest key there is (`total_frame`: total_frames,
    `eval.interva`: eval.interval, `terrain`: task.terrain). For runners.train's check of a
    command line's `key=value` before Hydra composes it (Hydra's answer: five lines, exit 1).
    A key below a null or interpolated value is not judged here (None)."""
    tree = OmegaConf.to_container(cfg, resolve=False)
    node, parts = tree, key.split(".")
    for depth, part in enumerate(parts):
        if isinstance(node, dict) and part in node:
            node = node[part]
            continue
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
            continue
        if node is None or isinstance(node, str) and "${" in node:
            return None
        where = ".".join(parts[:depth])
        if not isinstance(node, (dict, list)):
            return f"{where} is a value ({node!r}), not a group of keys: no key {key}"
        return f"no key {key} in the config{_closest(tree, parts[:depth], part, key)}"
    return None


def _closest(tree: dict, prefix: list[str], part: str, key: str) -> str:
    """'; did you mean X?' for the key nearest to `key`: a sibling spelt alike, else a key
    of that last name elsewhere, else the nearest dotted path (difflib); else the siblings."""
    siblings = {}
    node = tree
    for p in prefix:
        node = node[p] if isinstance(node, dict) else node[int(p)]
    if isinstance(node, dict):
        siblings = {str(k): ".".join([*prefix, str(k)]) for k in node}
    paths = list(_paths(tree))
    near = difflib.get_close_matches(part, list(siblings), n=1, cutoff=0.6)
    if near:
        return f"; did you mean {siblings[near[0]]}?"
    same_name = [p for p in paths if p.rsplit(".", 1)[-1] == part]
    if same_name:
        return f"; did you mean {same_name[0]}?"
    near = difflib.get_close_matches(key, paths, n=1, cutoff=0.6)
    if near:
        return f"; did you mean {near[0]}?"
    return f"; {'.'.join(prefix) or 'the top level'} has: {', '.join(siblings)}" if siblings else ""


def _paths(node, prefix=""):
    """Every dotted key of a plain config tree, parents before children."""
    if isinstance(node, dict):
        for k, v in node.items():
            path = f"{prefix}{k}"
            yield path
            yield from _paths(v, path + ".")


def resolve_device(name: str) -> torch.device:
    """'auto' picks cuda when present, else cpu; anything else not cpu/cuda is a ConfigError."""
    import torch  # here, not at the top: the rest of the checks run without torch loaded

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise ConfigError(f"unknown device {name!r}; allowed: auto, cpu, cuda, cuda:<index>") from None
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"device {name!r}: muscoord runs on cpu or cuda; use device=auto, cpu or cuda")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device {name!r} asked for but no CUDA device is present; use device=cpu or auto")
    return device


def positive_int(name: str, value) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ConfigError(f"{name} must be a positive integer, got {value!r}")
    return value


def metrics_interval(cfg: DictConfig) -> int:
    """Frames per metrics.csv row (`metrics_interval`, 50 when absent), the same for every learner."""
    value = cfg.get("metrics_interval", METRICS_INTERVAL)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"metrics_interval must be a positive integer (frames per metrics.csv row), got {value!r}")
    return value


def budgets(cfg: DictConfig) -> list[int]:
    """The frames of a run's full evaluations, ascending: eval.at_frames and total_frames
    (results.json's); ConfigError for a value that is not a positive whole number."""
    at = cfg.eval.get("at_frames", None)
    at = [] if at is None else (OmegaConf.to_container(at) if OmegaConf.is_config(at) else at)
    if isinstance(at, (int, str)) or not isinstance(at, (list, tuple)):
        raise ConfigError(f"eval.at_frames must be a list of frame counts, e.g. eval.at_frames=[25000,50000], "
                          f"got {at!r}")
    for value in at:
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"eval.at_frames={at}: {value!r} is not a positive whole number of frames")
    return sorted({*at, int(cfg.total_frames)})


def validate(cfg: DictConfig, *, device_here: bool = True) -> None:
    """Clear errors for values that would otherwise fail deep inside the run.

    device_here=False checks `device`'s name only, not whether this machine has it: for a
    sweep's jobs checked where they are launched, which may not be where they run (Slurm)."""
    try:  # a resolver's ConfigError (algo.gamma's discount, e.g. algo.c_nu=30 at 20 Hz, freq=0) surfaces here
        OmegaConf.to_container(cfg, resolve=True)
    except InterpolationResolutionError as err:
        cause = err.__cause__
        line = str(cause) if isinstance(cause, ConfigError) else str(err).splitlines()[0]
        raise ConfigError(line.removeprefix("ConfigError raised while resolving interpolation: ")) from None
    check_condition(cfg.task, cfg.obs.name)
    check_control_hz(cfg.freq, int(cfg.task.sim_hz))
    seed = cfg.seed
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**31:
        raise ConfigError(f"seed must be a whole number from 0 to 2**31 - 1, got {seed!r} "
                          f"({type(seed).__name__}); e.g. seed=3")
    for name in ("total_frames", "eval.interval", "eval.episodes", "eval.final_episodes", "checkpoint.interval",
                 "frames_per_batch", "num_envs", "algo.batch_size"):
        positive_int(name, OmegaConf.select(cfg, name))
    if cfg.total_frames <= cfg.algo.warmup_frames:
        raise ConfigError(
            f"total_frames={cfg.total_frames} is not above the random warm-up "
            f"algo.warmup_frames={cfg.algo.warmup_frames}: nothing would be learnt"
        )
    metrics_interval(cfg)
    block = int(cfg.frames_per_batch)
    off = [b for b in budgets(cfg) if b < int(cfg.total_frames) and b % block]
    if block > 1 and off:  # the loop looks at a run's frames once per block of env steps
        raise ConfigError(f"eval.at_frames={off}: not multiples of frames_per_batch={block}, whose blocks of env "
                          f"steps these budgets fall inside; use multiples of {block}, or frames_per_batch=1")
    check_choice("resume", cfg.resume, ("auto", "never"))
    check_choice("algo.precision", str(cfg.algo.get("precision", "fp32")), PRECISIONS)
    for key, default in LEGACY_LEARNER_KEYS.items():
        if cfg.algo.get(key, default) != default:
            raise ConfigError(legacy_key_refusal(key, cfg.algo.get(key)))
    check_logger(cfg)
    check_device_name(cfg.device)
    if device_here:
        resolve_device(str(cfg.device))  # cuda asked for without one, before any folder (loads torch: last)


def identity(cfg: DictConfig) -> dict:
    """What identifies a run in tables: task, controller, obs, freq, seed, budget."""
    return {
        "task": str(cfg.task.name),
        "density": float(cfg.task.density),
        "mass_scale": float(cfg.task.mass_scale),
        "controller": str(cfg.controller.tag),
        "obs": str(cfg.obs.name),
        "freq": int(cfg.freq),
        "seed": int(cfg.seed),
        "total_frames": int(cfg.total_frames),
    }
