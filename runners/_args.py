"""key=value arguments for the small runners (evaluate, analyze)."""

from __future__ import annotations

import sys

from muscoord.config import ConfigError


def parse_key_values(argv, allowed, usage: str, required=("run",)) -> dict[str, str]:
    """{key: value} from `key=value` items; ConfigError names unknown or missing keys."""
    args = {}
    for item in argv:
        if item in ("-h", "--help"):
            print(usage)
            sys.exit(0)
        if "=" not in item:
            raise ConfigError(f"argument {item!r} is not key=value; usage:\n{usage}")
        key, value = item.split("=", 1)
        args[key] = value
    unknown = sorted(set(args) - set(allowed))
    if unknown:
        raise ConfigError(f"unknown arguments {unknown}; allowed: {', '.join(sorted(allowed))}")
    for key in required:
        if key not in args:
            raise ConfigError(f"{key}=... is required; usage:\n{usage}")
    return args
