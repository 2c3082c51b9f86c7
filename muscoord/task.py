"""Validate a task config (conf/task/*.yaml): the body and the task as data (docs/experiment.md §2, §5, §6).

`validate_task(task)` raises ConfigError naming the bad key, its value and what is
allowed, before anything is compiled or simulated.
"""

from __future__ import annotations

import math

from muscoord.config import ConfigError


def _number(task, key: str):
    node = task
    for part in key.split("."):
        if node is None or part not in node:
            raise ConfigError(f"task.{key} is missing from the task config")
        node = node[part]
    try:
        value = float(node)
    except (TypeError, ValueError):
        raise ConfigError(f"task.{key} must be a number, got {node!r}") from None
    if not math.isfinite(value):
        raise ConfigError(f"task.{key} must be finite, got {node!r}")
    return value


def _positive(task, key: str) -> float:
    value = _number(task, key)
    if value <= 0:
        raise ConfigError(f"task.{key} must be > 0, got {value:g}")
    return value


def _non_negative(task, key: str) -> float:
    value = _number(task, key)
    if value < 0:
        raise ConfigError(f"task.{key} must be >= 0, got {value:g}")
    return value


def _ordered(task, key: str) -> tuple[float, float]:
    node = task
    for part in key.split("."):
        node = node[part]
    if len(node) != 2:
        raise ConfigError(f"task.{key} must be a [low, high] pair, got {list(node)!r}")
    low, high = float(node[0]), float(node[1])
    if not low < high:
        raise ConfigError(f"task.{key} must be ordered low < high, got [{low:g}, {high:g}]")
    return low, high


def leg_reach(task) -> float:
    """Height (m) from the torso centre to the lowest point of the standing body."""
    seg = task.segments
    reach = float(seg.torso.length) / 2 + float(seg.thigh.length) + float(seg.shank.length)
    return reach + (float(seg.foot.radius) if "foot" in seg else float(seg.shank.radius))


def validate_task(task) -> None:
    """Raise ConfigError for any invalid body or task value of `task`."""
    sim_hz = _positive(task, "sim_hz")
    if not float(sim_hz).is_integer():
        raise ConfigError(f"task.sim_hz must be a whole number of Hz, got {sim_hz:g}")
    for key in ("density", "mass_scale", "friction.body", "friction.foot", "friction.ground",
                "terrain.spacing", "terrain.max_height", "terrain.length", "episode_seconds",
                "target_velocity", "qvel_clip", "muscles.k_max", "muscles.c_kd", "muscles.fixed_k_max"):
        _positive(task, key)
    _non_negative(task, "init_noise")
    if task.get("name") == "biped" or "cross_margin" in task:
        _non_negative(task, "cross_margin")  # δ of r_cross's hysteresis, m
    _number(task, "terrain.x_min")
    for key in task.reward:
        _non_negative(task, f"reward.{key}")
    for name in task.segments:
        for dim in task.segments[name]:
            _positive(task, f"segments.{name}.{dim}")
    _ordered(task, "healthy.z")
    _ordered(task, "healthy.pitch_deg")
    for joint in task.joints:
        if joint not in task.theta_eq_deg:
            raise ConfigError(f"task.theta_eq_deg has no range for joint {joint!r}")
        _ordered(task, f"theta_eq_deg.{joint}")
    init_z = _positive(task, "init_z")
    lowest = init_z - leg_reach(task)
    top = float(task.terrain.max_height)
    if lowest <= top:
        raise ConfigError(
            f"task.init_z = {init_z:g} m starts the body's lowest point at {lowest:.3f} m, not above "
            f"the terrain's top {top:g} m; raise init_z above {leg_reach(task) + top:.3f} m"
        )
    span = float(task.episode_seconds) * 4.0
    if float(task.terrain.x_min) + float(task.terrain.length) < span:
        raise ConfigError(
            f"task.terrain x_min + length = {float(task.terrain.x_min) + float(task.terrain.length):g} m "
            f"does not cover {task.episode_seconds:g} s at 4 m/s ({span:g} m)"
        )
