"""Fault and bad-input probes of the command line (issue 13), run for real; prints a table.

    python tests/fault_probes.py [--only NAME ...] [--out FILE.md]

Every probe runs `python -m runners.train` (or evaluate, report, grid, bench, analyze) in a
child process on a tiny config, injects one fault (a signal, a kill -9 at a chosen moment, a
corrupt or torn file, a full or read-only filesystem, a second process), then checks what a
user would: the failure said in one line without a traceback, nothing lost (a rerun
completes with every frame once, in order), nothing silently corrupted. The full-disk and
read-only probes mount a small tmpfs and a read-only bind mount: they need root (as CI and
these machines have); elsewhere they report `skipped`.

Not collected by pytest (the name does not start with test_): it takes several minutes.
The README's robustness table is its output.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOTAL = 2000
# one torch thread: two OpenMP threads on a loaded 2-core machine make these small updates ~20x slower
TINY = ["logger=none", "progress=false", "freq=20", f"total_frames={TOTAL}", "algo.hidden=[32,32]", "algo.num_threads=1",
        "algo.batch_size=32", "algo.warmup_frames=200", "eval.interval=1000", "eval.episodes=2",
        "eval.final_episodes=2", "eval.final_stochastic=false", "checkpoint.interval=400"]


@dataclass
class Outcome:
    name: str
    what: str          # what the probe did
    result: str        # what happened, in a few words
    ok: bool           # survived with nothing lost / a clean error
    line: str = ""     # the one-line message the user saw, if any


# ---------------------------------------------------------------------------- helpers
def cli(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", f"runners.{module}", *args]


def start(run: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(cli("train", f"hydra.run.dir={run}", *TINY, *extra), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run_train(run: Path, *extra: str, timeout=600) -> subprocess.CompletedProcess:
    cmd = cli("train", f"hydra.run.dir={run}", *TINY, *extra)
    try:
        return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as err:  # a hang is a finding, not a crash of the probes
        return subprocess.CompletedProcess(cmd, -9, err.stdout or "", f"(probe: no exit within {timeout} s)")


def frames(run: Path) -> list[int]:
    path = run / "metrics.csv"
    if not path.exists():
        return []
    with path.open() as f:
        out = []
        for row in csv.DictReader(f):
            try:
                out.append(int(row["frames"]))
            except (TypeError, ValueError):
                out.append(-1)  # a torn or garbled row
        return out


def wait_for(cond, proc: subprocess.Popen | None = None, timeout=240.0, poll=0.05) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        if cond():
            return True
        if proc is not None and proc.poll() is not None:
            return cond()
        time.sleep(poll)
    return False


def last_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1].strip() if lines else ""


def clean_error(proc) -> tuple[bool, str]:
    """Non-zero exit, no traceback, a last line that says what went wrong."""
    err = proc.stderr or ""
    line = last_line(err) or last_line(proc.stdout or "")
    return proc.returncode != 0 and "Traceback" not in err, line


def complete(run: Path) -> tuple[bool, str]:
    """results.json present and metrics.csv's frames strictly increasing, ending at TOTAL."""
    fr = frames(run)
    if not (run / "results.json").exists():
        return False, "no results.json"
    if any(b <= a for a, b in zip(fr, fr[1:])) or -1 in fr:
        return False, f"metrics frames repeat, go back or are torn ({len(fr)} rows)"
    if not fr or fr[-1] != TOTAL:
        return False, f"metrics end at {fr[-1] if fr else None}, not {TOTAL}"
    return True, f"complete, {len(fr)} rows in order"


def log_has(run: Path, *words: str) -> bool:
    path = run / "train.log"
    text = path.read_text(errors="replace").lower() if path.exists() else ""
    return all(w.lower() in text for w in words)


def ckpt_frames(path: Path) -> int | None:
    import torch

    try:
        return int(torch.load(path, map_location="cpu", weights_only=False)["frames"])
    except Exception:  # noqa: BLE001 - a probe reads whatever is there
        return None


def snapshot(folder: Path) -> dict[str, tuple[str, int]]:
    """{relative path: (sha1, mtime_ns)} of every file below folder."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(folder))] = (hashlib.sha1(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
    return out


def kill9(proc: subprocess.Popen) -> None:
    """kill -9 the run; one that already ended (it outran the probe's poll) is said, not a trace."""
    if proc.poll() is None:
        try:
            os.kill(proc.pid, signal.SIGKILL)
        except ProcessLookupError:  # ended between the poll and the kill
            pass
    proc.wait()
    if proc.returncode != -signal.SIGKILL:
        print(f"     (the run ended by itself, exit {proc.returncode}, before the probe's kill -9)", flush=True)


def killed_after_first_checkpoint(run: Path) -> int:
    """Start a tiny run in `run`, kill -9 it once its first checkpoint is written; its pid."""
    proc = start(run)
    wait_for(lambda: (run / "checkpoint.pt").exists(), proc)
    kill9(proc)
    return proc.pid


def resume_and_check(name: str, what: str, run: Path, *, expect_log=()) -> Outcome:
    again = run_train(run)
    ok, result = complete(run)
    if again.returncode != 0:
        return Outcome(name, what, f"rerun failed (exit {again.returncode})", False, last_line(again.stderr))
    missing = [w for w in expect_log if not log_has(run, w)]
    if missing:
        return Outcome(name, what, f"{result}; train.log lacks {missing}", False)
    return Outcome(name, what, result, ok)


def mounted(cmd: list[str]) -> bool:
    return subprocess.run(cmd, capture_output=True).returncode == 0


# ---------------------------------------------------------------------------- faults
def kill_at(name, what, moment, tmp: Path) -> Outcome:
    run = tmp / name
    proc = start(run)
    if not wait_for(lambda: moment(run), proc):
        proc.kill()
        return Outcome(name, what, "moment not reached (run too fast or failed)", False, last_line(proc.stderr.read()))
    kill9(proc)
    return resume_and_check(name, what, run)


def probe_kills(tmp: Path) -> list[Outcome]:
    out = [
        kill_at("kill9_warmup", "kill -9 during the random warm-up", lambda r: 0 < len(frames(r)) and frames(r)[-1] < 200, tmp),
        kill_at("kill9_training", "kill -9 between checkpoints, mid-training",
                lambda r: (r / "checkpoint.pt").exists() and frames(r) and frames(r)[-1] >= 900, tmp),
        kill_at("kill9_final_eval", "kill -9 in the final evaluation (all frames trained)",
                lambda r: frames(r) and frames(r)[-1] == TOTAL and not (r / "results.json").exists(), tmp),
    ]
    # during a checkpoint write: catch a temp file in the folder
    run = tmp / "kill9_checkpoint_write"
    proc = start(run)
    caught = wait_for(lambda: any(p.name.endswith(".tmp") for p in run.glob("*")) if run.exists() else False,
                      proc, poll=0.0005)
    if proc.poll() is None:
        kill9(proc)
    what = "kill -9 while a checkpoint is being written"
    o = resume_and_check("kill9_checkpoint_write", what, run)
    if not caught:
        o.result += " (no temp file caught: killed at the end instead)"
    out.append(o)
    return out


def probe_signal(sig: signal.Signals, tmp: Path) -> Outcome:
    name = f"signal_{sig.name}"
    run = tmp / name
    proc = start(run)
    what = f"{sig.name} mid-training"
    if not wait_for(lambda: frames(run) and frames(run)[-1] >= 700, proc):
        proc.kill()
        return Outcome(name, what, "moment not reached", False)
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        kill9(proc)
        return Outcome(name, what, "did not stop within 60 s", False)
    stopped_at = frames(run)[-1] if frames(run) else None
    saved = ckpt_frames(run / "checkpoint.pt")
    line = last_line(err)
    if proc.returncode == 0 or "Traceback" in err:
        return Outcome(name, what, f"exit {proc.returncode}, traceback={'Traceback' in err}", False, line)
    if saved != stopped_at:
        return Outcome(name, what, f"checkpoint at {saved}, last metrics row {stopped_at}: frames lost", False, line)
    o = resume_and_check(name, what, run, expect_log=(sig.name,))
    o.result = f"exit {proc.returncode}, checkpoint at frame {saved}; rerun: {o.result}"
    o.line = line
    return o


def probe_two_processes(tmp: Path) -> Outcome:
    name, what = "two_processes", "a second process on a live run's folder"
    run = tmp / name
    first = start(run)
    if not wait_for(lambda: len(frames(run)) > 0, first):
        first.kill()
        return Outcome(name, what, "first run did not start", False)
    second = run_train(run, timeout=120)
    ok2, line = clean_error(second)
    first.communicate(timeout=300)
    ok, result = complete(run)
    names_holder = str(first.pid) in (second.stderr or "")
    return Outcome(name, what, f"second refused (exit {second.returncode}, names pid: {names_holder}); first: {result}",
                   ok and ok2 and names_holder and first.returncode == 0, line)


def probe_stale_lock(tmp: Path) -> Outcome:
    name, what = "stale_lock", "rerun after a kill -9 left its lock behind"
    run = tmp / name
    killed_after_first_checkpoint(run)
    return resume_and_check(name, what, run)


def probe_torn_row(tmp: Path) -> Outcome:
    name, what = "torn_metrics_row", "kill -9, then a half-written last row in metrics.csv"
    run = tmp / name
    proc = start(run)
    wait_for(lambda: (run / "checkpoint.pt").exists() and frames(run) and frames(run)[-1] >= 700, proc)
    kill9(proc)
    with (run / "metrics.csv").open("a") as f:
        f.write("10")  # a row cut short by the kill, no newline
    return resume_and_check(name, what, run)


def probe_corrupt_latest(tmp: Path, how: str) -> Outcome:
    name = f"checkpoint_{how}"
    what = {"truncated": "latest checkpoint truncated to half", "garbage": "latest checkpoint is garbage bytes"}[how]
    run = tmp / name
    proc = start(run)
    wait_for(lambda: (run / "checkpoint.pt").exists() and frames(run) and frames(run)[-1] >= 1300, proc)
    kill9(proc)
    ck = run / "checkpoint.pt"
    data = ck.read_bytes()
    ck.write_bytes(data[: len(data) // 2] if how == "truncated" else os.urandom(len(data)))
    return resume_and_check(name, what, run, expect_log=("checkpoint.prev.pt",))


def probe_all_checkpoints_bad(tmp: Path) -> Outcome:
    name, what = "checkpoints_all_bad", "latest and previous checkpoints both garbage"
    run = tmp / name
    proc = start(run)
    wait_for(lambda: (run / "checkpoint.pt").exists() and frames(run) and frames(run)[-1] >= 1300, proc)
    kill9(proc)
    for p in run.glob("checkpoint*.pt"):
        p.write_bytes(b"not a checkpoint")
    before = snapshot(run)
    again = run_train(run)
    ok, line = clean_error(again)
    kept = {k: v[0] for k, v in snapshot(run).items() if k.startswith("checkpoint")} == \
           {k: v[0] for k, v in before.items() if k.startswith("checkpoint")}
    return Outcome(name, what, f"exit {again.returncode}, checkpoints kept as they were: {kept}", ok and kept, line)


def probe_disk_full(tmp: Path) -> Outcome:
    name, what = "disk_full", "run folder on a full filesystem (tmpfs of 3 MB), then space freed"
    mnt = tmp / "small_fs"
    mnt.mkdir()
    if not mounted(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)]):
        return Outcome(name, what, "skipped (cannot mount tmpfs here)", True)
    try:
        run = mnt / "run"
        # fill most of it, leaving room for the config and the metrics but not a checkpoint
        (mnt / "filler").write_bytes(b"\0" * (2 * 1024 * 1024 + 700 * 1024))
        full = run_train(run)
        ok, line = clean_error(full)
        says = "no space left on device" in (full.stderr or "").lower()
        temps = [p.name for p in run.glob("*.tmp*")] if run.exists() else []
        (mnt / "filler").unlink()
        subprocess.run(["mount", "-o", "remount,size=200m", str(mnt)], check=True)
        after = resume_and_check(name, what, run)
        return Outcome(name, what, f"says no space: {says}; temp files left: {temps or 'none'}; after freeing: {after.result}",
                       ok and says and not temps and after.ok, line)
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def probe_read_only(tmp: Path) -> list[Outcome]:
    what = "a finished run on a read-only mount: rerun, evaluate, report"
    src, ro = tmp / "ro_src", tmp / "ro_view"
    run_train(src / "run")
    ro.mkdir()
    if not (mounted(["mount", "--bind", str(src), str(ro)]) and mounted(["mount", "-o", "remount,bind,ro", str(ro)])):
        return [Outcome("read_only", what, "skipped (cannot bind-mount read-only here)", True)]
    try:
        run = ro / "run"
        skip = run_train(run)
        skipped = skip.returncode == 0 and "Traceback" not in skip.stderr
        ev = subprocess.run(cli("evaluate", f"run={run}", "episodes=2"), cwd=ROOT, capture_output=True, text=True,
                            timeout=300)
        ev_ok, ev_line = clean_error(ev)
        ran_first = "episodes" in (ev.stdout or "")  # it printed a result line: it ran before failing
        rep = subprocess.run(cli("report", str(ro), "--out", str(tmp / "ro_report")), cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
        return [
            Outcome("read_only_skip", "rerun of a finished run on a read-only mount",
                    f"exit {skip.returncode}", skipped, last_line(skip.stdout) or last_line(skip.stderr)),
            Outcome("read_only_evaluate", "runners.evaluate with its output on a read-only mount",
                    f"exit {ev.returncode}, refused before running: {not ran_first}", ev_ok and not ran_first, ev_line),
            Outcome("read_only_report", "runners.report of a read-only sweep, --out elsewhere",
                    f"exit {rep.returncode}", rep.returncode == 0 and "Traceback" not in rep.stderr,
                    last_line(rep.stdout)),
        ]
    finally:
        subprocess.run(["umount", "-l", str(ro)], capture_output=True)


def probe_refused_resume(tmp: Path) -> Outcome:
    name, what = "refused_resume", "rerun with a different config (algo.lr) on a run folder"
    run = tmp / name
    killed_after_first_checkpoint(run)
    before = snapshot(run)
    again = run_train(run, "algo.lr=0.001")
    ok, line = clean_error(again)
    same = snapshot(run) == before
    return Outcome(name, what, f"exit {again.returncode}, folder untouched: {same}, names key: {'algo.lr' in again.stderr}",
                   ok and same and "algo.lr" in again.stderr, line)


def probe_stale_temp(tmp: Path) -> Outcome:
    name, what = "stale_temp_file", "a dead process's checkpoint temp file in the folder"
    run = tmp / name
    pid = killed_after_first_checkpoint(run)
    stale = run / f"checkpoint.pt.{os.uname().nodename}.{pid}.tmp"
    stale.write_bytes(b"\0" * 1024)
    o = resume_and_check(name, what, run)
    o.result += f"; stale temp removed: {not stale.exists()}"
    o.ok = o.ok and not stale.exists()
    return o


def probe_report_repeated_frames(tmp: Path) -> Outcome:
    name, what = "report_repeated_frames", "runners.report of a finished run whose metrics.csv repeats frames"
    run = tmp / "sweep" / name
    run_train(run)
    with (run / "metrics.csv").open() as f:
        rows = f.read().splitlines()
    (run / "metrics.csv").write_text("\n".join(rows + rows[1:4]) + "\n")
    rep = subprocess.run(cli("report", str(tmp / "sweep"), "--out", str(tmp / "rep_out")), cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    text = " ".join(p.read_text(errors="replace") for p in (tmp / "rep_out").glob("*.md")) if (tmp / "rep_out").exists() else ""
    flagged = "repeat" in (text + rep.stdout + rep.stderr).lower()
    return Outcome(name, what, f"exit {rep.returncode}, flagged: {flagged}", flagged and "Traceback" not in rep.stderr,
                   last_line(rep.stdout))


FAULTS = {
    "kills": probe_kills,
    "sigterm": lambda t: [probe_signal(signal.SIGTERM, t)],
    "sigint": lambda t: [probe_signal(signal.SIGINT, t)],
    "sigusr2": lambda t: [probe_signal(signal.SIGUSR2, t)],
    "two_processes": lambda t: [probe_two_processes(t)],
    "stale_lock": lambda t: [probe_stale_lock(t)],
    "torn_row": lambda t: [probe_torn_row(t)],
    "truncated": lambda t: [probe_corrupt_latest(t, "truncated")],
    "garbage": lambda t: [probe_corrupt_latest(t, "garbage")],
    "all_bad": lambda t: [probe_all_checkpoints_bad(t)],
    "disk_full": lambda t: [probe_disk_full(t)],
    "read_only": probe_read_only,
    "refused_resume": lambda t: [probe_refused_resume(t)],
    "stale_temp": lambda t: [probe_stale_temp(t)],
    "report_repeats": lambda t: [probe_report_repeated_frames(t)],
}

# ---------------------------------------------------------------------------- bad inputs
BAD_TRAIN = [
    "controller=foo", "obs=foo", "task=foo", "freq=7", "freq=0", "freq=-5", "freq=abc",
    "task=biped obs=partial", "task=biped obs=delayed", "controller=fi controller.stiffness=0",
    "controller=fi controller.stiffness=2000", "controller=fi controller.stiffness=abc", "num_envs=0",
    "seed=-1", "seed=abc", "seed=1.5", "seed=true", "total_frames=0", "total_frames=500 algo.warmup_frames=1000",
    "resume=maybe", "logger=foo", "device=cuda", "device=tpu", "eval.episodes=0", "eval.interval=0",
    "checkpoint.interval=-1", "frames_per_batch=0", "algo.batch_size=0", "task.density=-1", "task.init_z=0.01",
    "task.segments.thigh.length=-0.1", "task.target_velocity=abc", "task.healthy.z=[2,1]", "terrain=bumpy",
    "algo.c_nu=30", "logger=wandb logger.mode=foo", "algo.precision=fp8", "foo=1",
    "task=biped task.cross_margin=-1", "seeds=[]", "seeds=[1,1]", "seeds=[a]", "seed=1 seeds=[1,2]",
]


def probe_bad_inputs(tmp: Path) -> list[Outcome]:
    out = []
    done = tmp / "done_run"
    run_train(done)
    cases = [("train " + args, cli("train", f"hydra.run.dir={tmp / 'bad' / str(i)}", *TINY, *args.split()),
              tmp / "bad" / str(i)) for i, args in enumerate(BAD_TRAIN)]
    cases += [(f"{m} {a}".strip(), cli(m, *a.split()), None) for m, a in [
        ("evaluate", ""), ("evaluate", "run=/nonexistent"), ("evaluate", f"run={done} episodes=0"),
        ("evaluate", f"run={done} terrain=bumpy"), ("evaluate", f"run={done} policy=foo"),
        ("evaluate", f"run={done} bogus=1"), ("evaluate", f"run={done} seed=abc"),
        ("report", "/nonexistent"), ("report", str(tmp / "bad")), ("grid", "experiment=foo"),
        ("bench", "env --freq 7"), ("bench", "env --num-envs 0"), ("analyze", "run=/nonexistent"),
    ]]
    (tmp / "bad").mkdir(exist_ok=True)
    for label, cmd, folder in cases:
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
        ok, line = clean_error(proc)
        left = folder is not None and folder.exists()
        out.append(Outcome("bad_input", label, f"exit {proc.returncode}" + ("; left a folder" if left else ""),
                           ok and not left, line))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="*", help=f"probes to run: {', '.join([*FAULTS, 'bad_inputs'])}")
    parser.add_argument("--out", help="also write the Markdown table to this file")
    args = parser.parse_args(argv)
    chosen = args.only or [*FAULTS, "bad_inputs"]
    outcomes: list[Outcome] = []
    with tempfile.TemporaryDirectory(prefix="muscoord-faults-") as d:
        for key in chosen:
            tmp = Path(d) / key
            tmp.mkdir()
            t0 = time.time()
            got = probe_bad_inputs(tmp) if key == "bad_inputs" else FAULTS[key](tmp)
            for o in got:
                print(f"{'ok  ' if o.ok else 'FAIL'} {o.name}: {o.what}: {o.result} | {o.line}", flush=True)
            print(f"     ({key}: {time.time() - t0:.0f} s)", flush=True)
            outcomes += got
            shutil.rmtree(tmp, ignore_errors=True)
    faults = [o for o in outcomes if o.name != "bad_input"]
    bad = [o for o in outcomes if o.name == "bad_input"]
    lines = ["| fault | what happened | survived, nothing lost | what the user saw |", "|---|---|---|---|"]
    lines += [f"| {o.what} | {o.result} | {'yes' if o.ok else '**no**'} | `{o.line[:160]}` |" for o in faults]
    if bad:
        lines += ["", f"Bad inputs: {sum(o.ok for o in bad)} of {len(bad)} a clean one-line error "
                      "(non-zero exit, no traceback, no folder left behind).", "",
                  "| input | result | clean | message |", "|---|---|---|---|"]
        lines += [f"| `{o.what}` | {o.result} | {'yes' if o.ok else '**no**'} | `{o.line[:160]}` |" for o in bad]
    table = "\n".join(lines)
    print("\n" + table)
    if args.out:
        Path(args.out).write_text(table + "\n")
    return 0 if all(o.ok for o in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
