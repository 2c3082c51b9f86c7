"""Long runs at the lowest priority (muscoord.priority): the session's scheduling group too, and only
where the session holds nothing but the run."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from muscoord import priority


def test_a_session_leader_sets_its_autogroup_nice_to_19(tmp_path, monkeypatch):
    group = tmp_path / "autogroup"
    group.write_text("/autogroup-7 nice 0\n")
    monkeypatch.setattr(priority, "AUTOGROUP", group)
    monkeypatch.setattr(os, "getsid", lambda pid: os.getpid())
    assert priority.lower_session_priority() is True
    assert group.read_text() == "19\n"


def test_a_process_in_someone_elses_session_leaves_the_group_alone(tmp_path, monkeypatch):
    group = tmp_path / "autogroup"
    group.write_text("/autogroup-7 nice 0\n")
    monkeypatch.setattr(priority, "AUTOGROUP", group)
    monkeypatch.setattr(os, "getsid", lambda pid: os.getpid() + 1)     # a shell leads the session
    assert priority.lower_session_priority() is False
    assert group.read_text() == "/autogroup-7 nice 0\n"


def test_no_autogroup_or_no_sessions_is_no_error(tmp_path, monkeypatch):
    monkeypatch.setattr(priority, "AUTOGROUP", tmp_path / "absent" / "autogroup")
    monkeypatch.setattr(os, "getsid", lambda pid: os.getpid())
    assert priority.lower_session_priority() is False
    monkeypatch.delattr(os, "getsid")                                   # Windows: no sessions
    assert priority.lower_session_priority() is False


@pytest.mark.skipif(not Path("/proc/self/autogroup").exists(), reason="the kernel has no autogroup scheduling")
def test_on_this_kernel_a_setsid_process_lowers_its_own_group_only():
    """A real child started in a new session: its group reads nice 19 afterwards, this test's group does not."""
    before = Path("/proc/self/autogroup").read_text()
    code = ("from muscoord.priority import lower_session_priority; print(lower_session_priority()); "
            "print(open('/proc/self/autogroup').read().strip())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         start_new_session=True).stdout.split("\n")
    if out[0] == "False":
        pytest.skip(f"the kernel refused the write ({out[1]})")
    assert out[1].endswith("nice 19")
    assert Path("/proc/self/autogroup").read_text() == before
