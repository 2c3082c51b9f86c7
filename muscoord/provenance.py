"""What produced a run: package versions and the code's git revision.

    provenance() -> {"versions": {"torch": "2.13.0", ..., "muscoord": "0.1.0"},
                     "git": {"revision": "<40 hex>", "dirty": False}}   # "git" only in a checkout

Recorded under the `provenance` key of a run's config.yaml and results.json. "dirty"
means tracked files differ from the revision (untracked files are not counted). No git,
or muscoord not imported from a git checkout (an installed wheel): no "git" key.
"""

from __future__ import annotations

import subprocess
from importlib import metadata
from pathlib import Path

PACKAGES = ("torch", "torchrl", "tensordict", "mujoco", "numpy", "muscoord")
# the folder holding the muscoord package: a checkout's top level when run from one
CODE_ROOT = Path(__file__).resolve().parent.parent


def versions() -> dict[str, str]:
    """Installed version of each of PACKAGES ("unknown" where the metadata is missing)."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "unknown"
    return out


def _git(*args: str) -> str | None:
    try:
        proc = subprocess.run(["git", "-C", str(CODE_ROOT), *args], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError):  # no git, or it hangs
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def git_revision() -> dict | None:
    """{"revision", "dirty"} of the checkout muscoord is imported from; None when it is none."""
    top = _git("rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != CODE_ROOT:  # not a checkout, or muscoord installed inside another repo
        return None
    revision = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    if not revision or status is None:
        return None
    return {"revision": revision, "dirty": bool(status)}


def provenance() -> dict:
    """{"versions": ..., "git": ...} (see the module docstring); never raises for a missing git."""
    out: dict = {"versions": versions()}
    git = git_revision()
    if git is not None:
        out["git"] = git
    return out
