"""One process per run folder: an exclusive `flock` on <run_dir>/run.lock.

    with RunLock(run_dir):      # FolderInUse when a live process holds it
        ...train...

The kernel drops a process's `flock` when the process ends, however it ends (kill -9
included), so a lock held is a live holder and a lock free is a free folder. The file
holds the holder's host, pid and start time (one JSON line) so that a refusal can name
it; a holder that ends cleanly empties the file, so a non-empty file found free was left
by a process that died, and taking it over is said in the log (`log_takeover`). On NFS, Linux maps
`flock` to POSIX locks, which hold across hosts.
"""

from __future__ import annotations

import errno
import fcntl
import json
import logging
import os
import socket
import time
from pathlib import Path

from muscoord.config import ConfigError

log = logging.getLogger("muscoord.runlock")

LOCK = "run.lock"
_READ_ONLY = (errno.EACCES, errno.EPERM, errno.EROFS)


class FolderInUse(ConfigError):
    """Another live process holds the run folder's lock; the message names it."""


def not_writable(run_dir: Path, err: OSError) -> ConfigError:
    """The one-line error for a run folder we must write to and cannot."""
    return ConfigError(f"run folder {run_dir} is not writable ({err.strerror}); it holds an unfinished run, "
                       f"so training would have to write there: make it writable or pick another hydra.run.dir")


def _describe(holder: dict) -> str:
    since = holder.get("since")
    when = time.strftime("%Y-%m-%d %H:%M:%S %Z", time.localtime(since)) if isinstance(since, (int, float)) else "?"
    return f"host {holder.get('host', '?')}, pid {holder.get('pid', '?')}, since {when}"


class RunLock:
    """An exclusive lock on a run folder for as long as the `with` block runs."""

    def __init__(self, run_dir: str | Path):
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK
        self._fd: int | None = None
        self.left_by: dict = {}

    def acquire(self) -> None:
        """Take the lock, or raise FolderInUse naming the live holder (host, pid, since)."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            if err.errno in _READ_ONLY:
                raise not_writable(self.run_dir, err) from None
            raise
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = self._read(fd)
            os.close(fd)
            raise FolderInUse(
                f"run folder {self.run_dir} is in use by another process ({_describe(holder)}); "
                f"wait for it to end or stop it, or pick another hydra.run.dir"
            ) from None
        self.left_by = self._read(fd)  # a holder that died without releasing; logged by log_takeover()
        me = {"host": socket.gethostname(), "pid": os.getpid(), "since": round(time.time(), 3)}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
            os.fsync(fd)
        except OSError:
            os.close(fd)
            raise
        self._fd = fd

    def log_takeover(self) -> None:
        """Say in the log (call it once train.log is attached) if the lock was left by a dead process."""
        if self.left_by:
            log.warning("%s: took over the lock left by a process that is gone (%s)", self.run_dir,
                        _describe(self.left_by))

    def release(self) -> None:
        """Empty the file (a clean end) and drop the lock."""
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)
        except OSError:  # a full or read-only disk: the lock still goes with the descriptor
            pass
        finally:
            os.close(self._fd)  # closing the last descriptor drops the flock
            self._fd = None

    @staticmethod
    def _read(fd: int) -> dict:
        try:
            text = os.pread(fd, 4096, 0).decode(errors="replace").strip()
            holder = json.loads(text) if text else {}
            return holder if isinstance(holder, dict) else {"host": "?", "pid": text[:40]}
        except (OSError, ValueError):
            return {"host": "?", "pid": "? (unreadable lock file)"}

    def __enter__(self) -> "RunLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
