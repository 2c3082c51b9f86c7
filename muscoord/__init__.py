"""muscoord: variable-impedance muscle coordination under a slow, half-blind policy.

    from muscoord import make_env
    env = make_env("monoped", "mc", "delayed", freq=5, num_envs=4)
"""

from muscoord.config import ConfigError
from muscoord.make import build_env, make_env

__all__ = ["ConfigError", "build_env", "make_env"]
