"""muscoord: variable-impedance muscle coordination under a slow, half-blind policy.

    from muscoord import make_env
    env = make_env("monoped", "mc", "delayed", freq=5, num_envs=4)
"""

import os as _os

# GNU OpenMP (torch's CPU threads) lets a worker spin 300k rounds after each parallel region
# before it sleeps. In the packed loop the env step comes between the update's ops: a spinning
# torch worker then holds the core mujoco.batch's second thread needs. 20k rounds keep the
# update's speed and give the env its core back: the 2-thread loop at 7.2-7.5 against
# 7.8-8.8 ms per learner-frame (AMD EPYC, docs/benchmarks.md). It takes effect only when set
# before torch loads OpenMP (runners/ import muscoord first); a value set by the user is kept.
_os.environ.setdefault("GOMP_SPINCOUNT", "20000")

from muscoord.config import ConfigError  # noqa: E402

__all__ = ["ConfigError", "build_env", "make_env"]


def __getattr__(name: str):
    """`make_env` and `build_env` load muscoord.make (torch, TorchRL, MuJoCo: ~5 s) on first
    use, so that what reads only configs and files (a refused config, the grid listing, the
    report's tables) starts without them."""
    if name in ("build_env", "make_env"):
        from muscoord import make

        return getattr(make, name)
    raise AttributeError(f"module 'muscoord' has no attribute {name!r}")
