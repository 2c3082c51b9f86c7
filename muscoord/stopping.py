"""Stop a run cleanly on SIGTERM, SIGINT or SIGUSR2.

    with StopSignals() as stop:
        for batch in ...:
            ...
            if stop.requested:   # checked at each batch boundary
                checkpoint(); raise RunStopped(...)

The handler only records the signal; the training loop checks `stop.requested` between
batches, writes a checkpoint and raises `RunStopped`. A second signal of the same kind
ends the process at once (its default action). Slurm sends SIGTERM on preemption and at
the time limit; submitit (hydra-submitit-launcher) sends itself SIGUSR2 before the limit and
installs its own handlers to requeue the job: `call_previous()` hands the signal on to such
a Python-level handler once the checkpoint is written, so the requeue still happens.
Leaving the `with` block restores the handlers found on entry (launchers reuse processes).

Exit code of a stopped run: 128 + the signal number (SIGTERM 143, SIGINT 130, SIGUSR2 140).
"""

from __future__ import annotations

import logging
import os
import signal
import threading

log = logging.getLogger("muscoord.stopping")

SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR2)


class RunStopped(RuntimeError):
    """The run stopped on a signal after writing a checkpoint; `exit_code` is 128 + signum."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum
        self.exit_code = 128 + signum


class StopSignals:
    """Turns SIGTERM/SIGINT/SIGUSR2 into a flag read at batch boundaries."""

    def __init__(self, signals=SIGNALS):
        self.signals = tuple(signals)
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""

    def _handle(self, signum, frame) -> None:
        if self.signum == signum:  # asked twice: the signal's default action, now
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        if self.signum is None:
            self.signum = signum
            log.warning("received %s: stopping at the end of this batch (a second %s stops at once)",
                        signal.Signals(signum).name, signal.Signals(signum).name)

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is not threading.main_thread():
            log.info("not in the main thread: signals are left to the launcher (no checkpoint on SIGTERM)")
            return self
        for signum in self.signals:
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    def call_previous(self) -> None:
        """Hand the received signal on to the Python handler that was installed before ours
        (e.g. submitit's requeue), if there was one; the default ones are left alone."""
        previous = self._previous.get(self.signum)
        if callable(previous) and previous is not signal.default_int_handler:
            log.info("handing %s on to the handler installed before ours (%s)", self.name,
                     getattr(previous, "__qualname__", previous))
            previous(self.signum, None)
