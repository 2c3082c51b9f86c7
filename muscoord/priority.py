"""The lowest CPU priority for long runs, so that work beside them (tests, a report) gets the CPU first.

    lower_session_priority()   # in a process that leads its own session (started by `setsid`)

`nice 19` alone is not enough on Linux with autogroup scheduling
(/proc/sys/kernel/sched_autogroup_enabled = 1): every session is a scheduling group of its own,
whose share of a CPU is set by the group's nice (0 by default) whatever the nice of the processes
in it. So a nice-19 training started by `setsid` still took half the CPU from work in another
session: measured on the Zen 5 EPYC VM (2 cores, the two fidelity chains running), two
single-threaded loops of 1.7 CPU-seconds each took 3.3 s of wall time beside the chains' group at
group nice 0 and 1.7-2.0 s at group nice 19. Only a session that holds nothing but the long run
is lowered, so that a shell's own session (and the editor in it) keeps its priority.
"""

from __future__ import annotations

import os
from pathlib import Path

AUTOGROUP = Path("/proc/self/autogroup")   # "/autogroup-<n> nice <k>"; writing "19" sets the group's nice
LOWEST = 19


def lower_session_priority() -> bool:
    """Set the nice of this process's autogroup to 19 where the process leads its own session (so the
    group holds only it and the children it starts); True when it did, False where it does not lead
    its session or the kernel has no autogroup (no /proc/self/autogroup, or it is not writable; no
    sessions at all on Windows)."""
    if not hasattr(os, "getsid") or os.getsid(0) != os.getpid():
        return False
    try:
        AUTOGROUP.write_text(f"{LOWEST}\n")
    except OSError:
        return False
    return True
