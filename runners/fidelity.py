"""The headline row beside the paper: train the fidelity run, publish it, rebuild its docs page.

    python -m runners.fidelity train $HOME/muscoord-runs/fidelity     # start or resume, 2 cores, nice 19
    python -m runners.fidelity status $HOME/muscoord-runs/fidelity    # how far each step of each chain got
    python -m runners.fidelity publish $HOME/muscoord-runs/fidelity   # -> docs/data/fidelity/
    python -m runners.fidelity page                                   # docs/fidelity.md + docs/img/fidelity.png

`train RUNS [--dry-run]` runs experiment=fidelity into RUNS as two chains of
`runners.train` at the lowest priority (nice 19), one torch thread each: MC to 1M frames,
then one ablation of MC; MO and FI300 to 300k, then the other two ablations of MC, then MO and
FI300 on to 1M (an extension). The ablations (muscoord.report.fidelity.ABLATIONS, their chain
ABLATION_CHAIN) run 200k frames each into RUNS_ablations/<name>: a sibling, so that no report
of RUNS mixes them with MC's own runs. It trains or resumes every pack
where it stopped, so the same command goes on after any stop; each chain's output is
appended to RUNS.<chain>.log. SIGTERM or SIGINT is passed to the trainings (they checkpoint).

`status RUNS` prints, per chain and step, its runs' counts (done, partial, pending), the
frames its partial runs reached and, from the slowest one's metrics.csv, its pace over its last
5,000 frames and the hours to its next full evaluation and to the step's total, from the
folders alone (runners.grid's look, nothing run).

`publish RUNS [--to DIR]` copies, per run below RUNS, its config.yaml, its full evaluations
(results_at/<frames>.json and .episodes.csv) and its exported policy (policy.pt: the actor
alone, of its latest checkpoint where that is a budget it was evaluated at) into DIR (default
docs/data/fidelity), at the run's relative path, and RUNS_ablations into DIR/ablations; never a
checkpoint. `page [--from DIR] [--page FILE] [--figure PNG]` rebuilds the generated block of
docs/fidelity.md (the paper's row beside ours at every whole budget, every seed, the settled
flags, the ablations, the computed conclusion) and its figure from DIR alone, so a fresh
clone rebuilds the page without the run folders. An exported policy scores as a run does:
`python -m runners.evaluate run=docs/data/fidelity/monoped/substituted/5hz/mc/seed0 out=/tmp/e.json`.
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

from omegaconf import OmegaConf

from muscoord.config import ConfigError
from muscoord.grid import grid_jobs, grid_runs
from muscoord.publish import evaluated_runs, publish
from muscoord.report import fidelity
from muscoord.report.budgets_at import Margins
from muscoord.report.budgets_at_figure import frames_label
from muscoord.rundir import CONFIG, METRICS

ROOT = Path(__file__).resolve().parent.parent
PUBLISHED = ROOT / "docs" / "data" / "fidelity"
PAGE = ROOT / "docs" / "fidelity.md"
FIGURE = ROOT / "docs" / "img" / "fidelity.png"
PACE_WINDOW = 5000  # frames: status reads a step's pace over its runs' last this many


def ablation_runs(runs: Path) -> Path:
    """The folder of the ablations' sweeps: RUNS_ablations, beside RUNS (not inside: a report of RUNS
    would count an ablated MC run as one of MC's own)."""
    return runs.parent / f"{runs.name}_ablations"


# which chain runs each ablation after its required work, in this order: the MC chain once MC has
# its 1M, the other once MO and FI300 have their 300k (each chain then holds about 20 h on the
# 2-core EPYC VM); long_horizon first, as the measured objective points at it (docs/fidelity.md)
ABLATION_CHAIN = {"long_horizon": "mo_fi300", "hopper_mass": "mo_fi300", "hopper_ctrl_cost": "mc"}


def chains(runs: Path) -> dict[str, list[list[str]]]:
    """{chain name: its runners.train commands, run one after another}: the fidelity run's plan.
    Each chain does its share of the issue's required work first (MC to 1M; MO and FI300 to 300k),
    then its ablations (ABLATION_CHAIN, about 3.7 core-hours each); the second chain then takes
    MO and FI300 on to 1M."""
    train = [sys.executable, "-m", "runners.train", "-m", "experiment=fidelity"]
    common = ["logger=none", "progress=false", "algo.num_threads=1"]
    ablations = {name: train + ["controller=mc", f"total_frames={fidelity.ABLATION_FRAMES}", *overrides] + common
                 + [f"hydra.sweep.dir={ablation_runs(runs) / name}"]
                 for name, (overrides, _) in fidelity.ABLATIONS.items()}
    common = common + [f"hydra.sweep.dir={runs}"]

    def of(chain: str) -> list[list[str]]:
        return [ablations[name] for name, runs_in in ABLATION_CHAIN.items() if runs_in == chain]
    return {"mc": [train + ["controller=mc"] + common, *of("mc")],
            "mo_fi300": [train + ["controller=mo,fi300", "total_frames=300000"] + common,
                         *of("mo_fi300"),
                         train + ["controller=mo,fi300"] + common]}


def step_status(command: list[str]) -> str:
    """'<the step's overrides>: N runs: d done, p partial (at f1-f2 frames; its pace and when its
    next budgets come), q pending' of one chain command (`chains`), read from its run folders as
    runners.grid reads them."""
    from runners.grid import status, tally

    at = command.index("runners.train") + 1
    args = [a for a in command[at:] if a != "-m"]
    name = args[0].removeprefix("experiment=")
    overrides = args[1:]
    jobs = grid_jobs(name, overrides)
    runs = grid_runs(name, jobs, [o for o in overrides if o.startswith("hydra.")])
    states = [status(r.folder, r.total_frames) for r in runs]
    partial = sorted(((int(s.split()[1]), r) for s, r in zip(states, runs) if s.startswith("partial")),
                     key=lambda pair: pair[0])
    count = tally(states)
    shown = [o for o in overrides if o.split("=")[0] not in ("logger", "progress", "algo.num_threads")]
    at_frames = ""
    if partial:
        first, last = partial[0][0], partial[-1][0]
        span = f"{first:,}" if first == last else f"{first:,}–{last:,}"
        at_frames = f" (at {span} frames{eta(partial[0][1].folder, first, partial[0][1].total_frames)})"
    return (f"{' '.join(shown)}: {len(runs)} runs: {count['done']} done, {count['partial']} partial{at_frames}, "
            f"{count['pending']} pending")


def pace(folder: Path, window: int = PACE_WINDOW) -> float | None:
    """Frames per second of the run over its last `window` frames of metrics.csv (its wall time
    carries on over resumes); None without two rows that far apart in wall time."""
    try:
        with (folder / METRICS).open() as f:
            rows = [(int(r["frames"]), float(r["wall_time_s"])) for r in csv.DictReader(f)]
    except (OSError, KeyError, ValueError, TypeError):
        return None
    if len(rows) < 2:
        return None
    end_frames, end_wall = rows[-1]
    start = next((r for r in rows if r[0] >= end_frames - window), rows[0])
    if start[0] >= end_frames or end_wall <= start[1]:
        return None
    return (end_frames - start[0]) / (end_wall - start[1])


def eta(folder: Path, frames: int, total: int | None) -> str:
    """'; 11.7 frames/s over its last 5,000: 400k in 2.0 h, 1M in 16.3 h' for the slowest run of
    a step (its next full-evaluation budget, from its config.yaml, and the step's total), or ''."""
    rate = pace(folder)
    if rate is None:
        return ""
    budgets = []
    try:
        saved = OmegaConf.load(folder / CONFIG)
        budgets = [int(b) for b in (OmegaConf.select(saved, "eval.at_frames") or [])]
    except (OSError, ValueError, TypeError):
        pass
    ahead = [b for b in sorted(budgets) if frames < b and (total is None or b < total)][:1]
    if total is not None and total > frames:
        ahead.append(total)
    when = ", ".join(f"{frames_label(b)} in {(b - frames) / rate / 3600:.1f} h" for b in ahead)
    return f"; {rate:.1f} frames/s over its last {PACE_WINDOW:,}" + (f": {when}" if when else "")


def run_chains(runs: Path) -> int:
    """Run `chains(runs)` side by side at nice 19; the largest exit code of the commands run."""
    runs.mkdir(parents=True, exist_ok=True)
    children: list[subprocess.Popen] = []
    codes: list[int] = []
    stopping = threading.Event()

    def chain(name: str, commands: list[list[str]]) -> None:
        with open(f"{runs}.{name}.log", "a") as log:
            for command in commands:
                if stopping.is_set():
                    return
                child = subprocess.Popen(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                         preexec_fn=lambda: os.nice(19))
                children.append(child)
                codes.append(child.wait())
                if codes[-1] != 0:
                    return

    def stop(signum, _frame) -> None:
        stopping.set()
        for child in children:
            if child.poll() is None:
                child.send_signal(signum)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    threads = [threading.Thread(target=chain, args=item) for item in chains(runs).items()]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return max(codes, default=0)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m runners.fidelity", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    trn = sub.add_parser("train", help="start or resume the fidelity run: two chains of runners.train at nice 19")
    trn.add_argument("runs", help="the sweep folder, outside the work tree (e.g. $HOME/muscoord-runs/fidelity)")
    trn.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    sta = sub.add_parser("status", help="how far each step of each chain got (from the run folders)")
    sta.add_argument("runs", help="the sweep folder the run trains into")
    pub = sub.add_parser("publish", help="copy the run's evaluations and exported policies into the repository")
    pub.add_argument("runs", help="the fidelity sweep folder (hydra.sweep.dir of experiment=fidelity)")
    pub.add_argument("--to", default=str(PUBLISHED), help="published folder (default docs/data/fidelity)")
    page = sub.add_parser("page", help="rebuild docs/fidelity.md's generated block and its figure")
    page.add_argument("--from", dest="source", default=str(PUBLISHED), help="published folder")
    page.add_argument("--page", default=str(PAGE), help="the page (default docs/fidelity.md)")
    page.add_argument("--figure", default=str(FIGURE), help="the figure (default docs/img/fidelity.png)")
    defaults = Margins()
    page.add_argument("--margin-success", type=float, default=defaults.success, metavar="POINTS")
    page.add_argument("--margin-return", type=float, default=defaults.normalized_return, metavar="X")
    args = parser.parse_args(argv)
    try:
        if args.command == "train":
            runs = Path(args.runs).expanduser().resolve()
            if args.dry_run:
                for name, commands in chains(runs).items():
                    for command in commands:
                        print(f"{name}: " + " ".join(command[1:]))
                return
            sys.exit(run_chains(runs))
        if args.command == "status":
            for name, commands in chains(Path(args.runs).expanduser().resolve()).items():
                for i, command in enumerate(commands, 1):
                    print(f"{name} {i}/{len(commands)}: {step_status(command)}", flush=True)
            return
        if args.command == "publish":
            runs = Path(args.runs).expanduser()
            done = publish(runs, args.to)
            ablated = ablation_runs(runs.resolve())
            if ablated.is_dir() and evaluated_runs(ablated):  # one has a budget: runs only started do not count
                done += publish(ablated, Path(args.to) / fidelity.ABLATIONS_DIR)
            print(f"{args.to}: {len(done)} runs published (config.yaml, results_at/, policy.pt)")
        else:
            margins = Margins(args.margin_success, args.margin_return)
            table = fidelity.read(args.source)
            fidelity.write_page(table, Path(args.page), Path(args.figure), margins,
                                ablated=fidelity.read_ablations(args.source))
            budgets = ", ".join(f"{fidelity.grid.label(t)} {len(s.budgets)} budget{'s' * (len(s.budgets) != 1)}"
                                for t, s in table.items())
            print(f"{args.page}, {args.figure}: {budgets}")
    except BrokenPipeError:  # the reader stopped early (`status ... | head`): nothing went wrong
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the flush at exit must not fail again
        sys.exit(0)
    except (ConfigError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
