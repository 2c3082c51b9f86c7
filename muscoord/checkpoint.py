"""A run folder's checkpoint files: written whole or not at all, read with a fallback.

    save_checkpoint(state, run_dir / "checkpoint.pt")        # keeps the old one as checkpoint.prev.pt
    state, used = load_checkpoint(run_dir / "checkpoint.pt", required=("sac", "frames"))

Files in a run folder:
- `checkpoint.pt`: the latest checkpoint;
- `checkpoint.prev.pt`: the one before it, kept until `checkpoint.pt` is complete, so an
  unreadable latest checkpoint falls back to it (said in the log);
- `<name>.<host>.<pid>.tmp`: a file being written by process `pid` on `host`; renamed
  onto `<name>` once complete and on disk (fsync). `remove_stale_temps` deletes those of
  processes that are gone.

A write that fails for want of space raises `DiskFullError` ("no space left on device",
the path, what to do); its temp file is removed and the files it would replace are kept.

The replay buffer is saved as its filled rows only (`replay_state`), and its storage is
sized to what the run can store (`replay_capacity`), so a checkpoint grows with the run:
126 bytes per stored monoped transition (a default 100k-frame monoped run: ~14 MB).
"""

from __future__ import annotations

import errno
import logging
import math
import os
import re
import socket
from pathlib import Path
from typing import Callable

import torch
from tensordict import TensorDict

log = logging.getLogger("muscoord.checkpoint")

PREVIOUS_SUFFIX = ".prev"  # checkpoint.pt -> checkpoint.prev.pt
# temp names of older versions (no host or pid): stale whenever found
LEGACY_TEMPS = ("checkpoint.pt.tmp", "results.json.tmp", "metrics.tmp")
_DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
# what torch.save says when its C++ writer hits a full disk (a path, not a file object)
_DISK_FULL_TEXT = ("unexpected pos", "iostream error", "No space left on device")


class CheckpointError(RuntimeError):
    """No readable checkpoint, or a file that could not be written; the message names the files and what to do."""


class DiskFullError(CheckpointError):
    """A write failed for want of space ("no space left on device"); the previous file is intact."""


# ---------------------------------------------------------------------------- writing
def temp_path(path: Path) -> Path:
    """`<path>.<host>.<pid>.tmp`: the temp file this process writes `path` through."""
    return path.with_name(f"{path.name}.{socket.gethostname()}.{os.getpid()}.tmp")


def previous_path(path: Path) -> Path:
    """checkpoint.pt -> checkpoint.prev.pt."""
    return path.with_name(path.stem + PREVIOUS_SUFFIX + path.suffix)


def _is_disk_full(err: BaseException) -> bool:
    seen = err
    while seen is not None:  # torch may raise its RuntimeError with the OSError as context, or the reverse
        if isinstance(seen, OSError) and seen.errno in _DISK_FULL_ERRNOS:
            return True
        if isinstance(seen, RuntimeError) and any(t in str(seen) for t in _DISK_FULL_TEXT):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0] if text else ''}"[:300]


def write_atomic(path: Path, write: Callable, before_replace: Callable[[], None] | None = None) -> None:
    """Write `path` through its temp file: `write(binary file)`, flush, fsync, rename.

    `before_replace()` runs once the temp file is complete, just before the rename (the
    checkpoint keeps its predecessor there). A kill at any moment leaves `path` either
    old or new, never partial. A failure removes the temp file; a full disk raises
    DiskFullError, any other OSError a CheckpointError, both naming `path`.
    """
    path = Path(path)
    tmp = temp_path(path)
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        if before_replace is not None:
            before_replace()
        os.replace(tmp, path)
    except BaseException as err:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        kept = f"{path.name} is unchanged" if path.exists() else f"no {path.name} was written"
        if _is_disk_full(err) or isinstance(err, OSError):
            raise write_error(path, err, f"the temp file was removed and {kept}") from None
        raise
    _sync_folder(path.parent)


def write_error(path: Path, err: BaseException, kept: str = "") -> CheckpointError:
    """The one-line error for a failed write of `path`: DiskFullError ("no space left on
    device") when the filesystem is full, else CheckpointError; `kept` says what is intact."""
    kept = f"; {kept}" if kept else ""
    if _is_disk_full(err):
        return DiskFullError(f"no space left on device writing {path} ({_first_line(err)}){kept}. Free space on "
                             f"that filesystem (or move the run folder to another one) and run the same command "
                             f"again to resume")
    return CheckpointError(f"cannot write {path} ({_first_line(err)}){kept}. Check that the folder is writable, "
                           f"then run the same command again")


def _sync_folder(folder: Path) -> None:
    """fsync the folder so the rename itself is on disk (not every filesystem allows it)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def save_checkpoint(state: dict, path: Path, keep_previous: bool = True) -> None:
    """torch.save `state` to `path` atomically; the file it replaces becomes checkpoint.prev.pt.

    keep_previous=False leaves checkpoint.prev.pt as it is (the latest file was found
    unreadable and the run went on from the previous one: that one is worth keeping).
    """
    path = Path(path)

    def keep():
        if keep_previous and path.exists():
            previous = previous_path(path)
            link = temp_path(previous)
            try:  # a hard link: checkpoint.pt stays in place until the new one replaces it
                link.unlink(missing_ok=True)
                os.link(path, link)
                os.replace(link, previous)
            except OSError:  # no hard links on this filesystem: move it (a kill now leaves only .prev)
                link.unlink(missing_ok=True)
                os.replace(path, previous)

    write_atomic(path, lambda f: torch.save(state, f), before_replace=keep)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


_TEMP = re.compile(r"^(?P<stem>.+)\.(?P<pid>\d+)\.tmp$")


def remove_stale_temps(run_dir: Path) -> list[Path]:
    """Delete temp files in `run_dir` that no live process is writing; return them.

    Call it while holding the folder's run lock: a temp of another host cannot be
    checked, and with the lock held no process elsewhere writes this folder, so it is
    stale. On this host, a temp of a live process other than this one is kept.
    """
    host, me = socket.gethostname(), os.getpid()
    removed = []
    for path in sorted(Path(run_dir).glob("*.tmp")):
        match = _TEMP.match(path.name)
        if match is None:
            stale = path.name in LEGACY_TEMPS
        else:
            pid = int(match["pid"])
            here = match["stem"].endswith("." + host)
            stale = pid != me and not (here and _alive(pid))
        if stale and path.is_file():
            try:
                path.unlink()
            except OSError as err:
                log.warning("could not remove the stale temp file %s (%s)", path, err.strerror)
                continue
            removed.append(path)
    if removed:
        log.info("removed stale temp file(s) of processes that are gone: %s", ", ".join(p.name for p in removed))
    return removed


# ---------------------------------------------------------------------------- reading
def _read(path: Path, required, map_location) -> tuple[dict | None, str]:
    """(state, "") or (None, why it cannot be used)."""
    try:
        state = torch.load(path, map_location=map_location, weights_only=False)
    except Exception as err:  # truncated zip, garbage bytes, UnpicklingError, EOFError, ...
        return None, _first_line(err)
    if not isinstance(state, dict):
        return None, f"holds a {type(state).__name__}, not a checkpoint dict"
    # a key, or a tuple of keys of which one will do (("sac", "packed_sac"): a solo or a pack member's learner)
    missing = [key for key in required
               if not (any(k in state for k in key) if isinstance(key, tuple) else key in state)]
    if missing:
        frames = f" (frame {state['frames']})" if "frames" in state else ""
        names = [" or ".join(repr(k) for k in key) if isinstance(key, tuple) else repr(key) for key in missing]
        return None, f"lacks {', '.join(names)}{frames}"
    return state, ""


def load_checkpoint(path: Path, required=("sac", "frames"), map_location=None) -> tuple[dict, Path] | None:
    """(state, file read) of the newest readable checkpoint: `path`, else checkpoint.prev.pt.

    None when neither file exists. Falling back is logged with both files and the frame
    gone on from; when neither file is readable, CheckpointError names both and the remedy.
    """
    path = Path(path)
    previous = previous_path(path)
    problems = []
    for candidate in (path, previous):
        if not candidate.exists():
            if candidate == path and previous.exists():
                problems.append(f"the latest checkpoint {path} is missing (its replacement was cut short)")
            continue
        state, why = _read(candidate, required, map_location)
        if state is not None:
            if problems:
                log.warning("%s; going on from the previous checkpoint %s (frame %s)",
                            "; ".join(problems), candidate, state.get("frames"))
            return state, candidate
        problems.append(f"{'the latest checkpoint' if candidate == path else 'the previous checkpoint'} "
                        f"{candidate} is unreadable ({why})")
    if not problems:
        return None
    raise CheckpointError(
        f"no readable checkpoint in {path.parent}: {'; '.join(problems)}"
        f"{'' if previous.exists() else f'; there is no {previous.name} to fall back to'}. "
        f"Restore them from a backup, or delete {path.name} and {previous.name} to train this run again from frame 0"
    )


# ---------------------------------------------------------------------------- replay buffer
def replay_capacity(total_frames: int, frames_per_batch: int, num_envs: int, mirrored: bool, buffer_size: int) -> int:
    """Rows the run can store: its frames as the loop counts them, x2 when mirrored, <= buffer_size.

    The collector hands out whole batches of frames_per_batch x num_envs frames, so the
    last batch may run past total_frames; the biped stores every transition mirrored too.
    """
    batch = int(frames_per_batch) * int(num_envs)
    frames = math.ceil(int(total_frames) / batch) * batch
    return max(1, min(int(buffer_size), frames * (2 if mirrored else 1)))


def replay_state(replay) -> dict:
    """The filled rows of a replay buffer (copies, in storage order) and its write cursor.

    The "index" entry TorchRL adds to each row (its own slot number) is left out: writing
    the rows back in order recreates it.
    """
    n = len(replay)
    rows = replay.storage[:n].exclude("index").clone().to_dict() if n else None
    return {"rows": rows, "size": n, "writer": replay.writer.state_dict()}


def load_replay_state(replay, state: dict) -> None:
    """Fill an empty replay buffer from `replay_state`'s dict: the same rows, the same cursor.

    Also reads the whole-buffer state_dict of older checkpoints (its filled rows only).
    """
    if "_storage" in state:  # TensorDictReplayBuffer.state_dict() of older versions
        size = int(state["_storage"]["_len"])
        stored = state["_storage"]["_storage"]
        rows = TensorDict().load_state_dict(stored, strict=False)[:size] if size else None
        writer = dict(state.get("_writer", {"_cursor": size}))
        writer["_cursor"] = int(writer["_cursor"]) % max(1, replay.storage.max_size)  # a ring of its own size now
    else:
        size, rows, writer = int(state["size"]), state["rows"], state["writer"]
        rows = TensorDict(rows, batch_size=[size]) if size else None
    capacity = replay.storage.max_size
    if size > capacity:
        raise CheckpointError(f"the checkpoint's replay buffer holds {size} rows, more than this run's "
                              f"capacity {capacity}; was algo.buffer_size lowered?")
    if size:
        replay.extend(rows)  # rows 0..size-1 in storage order
    replay.writer.load_state_dict(writer)
