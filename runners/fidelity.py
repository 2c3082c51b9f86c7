"""The headline row beside the paper: train the fidelity run, publish it, rebuild its docs page.

    python -m runners.fidelity train $HOME/muscoord-runs/fidelity     # start or resume, 2 cores, nice 19
    python -m runners.fidelity status $HOME/muscoord-runs/fidelity    # how far each step of each chain got
    python -m runners.fidelity publish $HOME/muscoord-runs/fidelity   # -> docs/data/fidelity/
    python -m runners.fidelity page                                   # docs/fidelity.md + docs/img/fidelity.png
    python -m runners.fidelity publish $HOME/muscoord-runs/fidelity2 --name fidelity2   # the second run:
    python -m runners.fidelity page --name fidelity2                  # docs/data/fidelity2 -> docs/fidelity2.md
    python -m runners.fidelity replay --name fidelity2                # does it repeat the first run? exit 0 / 1

`train RUNS [--dry-run]` runs experiment=fidelity into RUNS as chains of `runners.train` at the
lowest priority (nice 19), in PRECISION, stage after stage (`stages`): first MC to 1M frames
alone, on both cores (trained on 2 torch threads, evaluated on 1: what one thread computes);
then, one torch thread each, side by side, the ablation `long_horizon` and the ablations
`hopper_mass` and `hopper_ctrl_cost` again; and MO and FI300 with Hopper's masses (the whole row of
`hopper_mass`), MO and FI300 to 300k, then MO and FI300 on to 1M (an extension). The ablations
(muscoord.report.fidelity.ABLATIONS) run 200k frames each into RUNS_ablations/<name>: a
sibling, so that no report of RUNS mixes them with MC's own runs. It trains or resumes every pack
where it stopped, so the same command goes on after any stop; each chain's output is
appended to RUNS.<chain>.log. SIGTERM or SIGINT is passed to the trainings (they checkpoint).

`status RUNS [--name NAME]` prints, per stage, chain and step, its runs' counts (done, partial, pending), the
frames its partial runs reached and, from the slowest one's metrics.csv, its pace over its last
5,000 frames and the hours to its next full evaluation and to the step's total, from the
folders alone (runners.grid's look, nothing run); then, for a run published as NAME (default
the folder's name where it is one of RUN_NAMES), the finished budgets docs/data/NAME lacks, and
whether those it has are the published ones again (a run started again from frame 0).

`publish RUNS [--name NAME] [--to DIR]` copies, per run below RUNS, its config.yaml, its full evaluations
(results_at/<frames>.json and .episodes.csv) and its exported policy (policy.pt: the actor
alone, of its latest checkpoint where that is a budget it was evaluated at) into DIR (default
docs/data/NAME; NAME is fidelity, the first run, or fidelity2, RUN_NAMES), at the run's
relative path, and RUNS_ablations into DIR/ablations; never a checkpoint; it refuses to delete
a budget published before that the run has not evaluated (another run's). `page [--name NAME]
[--from DIR] [--page FILE] [--figure PNG] [--against DIR] [--fill-from DIR]` rebuilds the
generated block of docs/NAME.md (the paper's row beside ours at every whole budget, every seed,
the settled flags, the ablations, the computed conclusion) and its figure docs/img/NAME.png from
DIR alone, so a fresh clone rebuilds the page without the run folders; for a run that repeats
another (REPLAYS: fidelity2 the first run) the page also carries the replay table, and shows the
other run's MO and FI300, labelled as its, while it has no whole budget of them (--fill-from: the
conclusion then reads the whole row). `replay [--name NAME] [--from DIR] [--against DIR]` prints
that table (muscoord.report.replay: every budget both published, deterministic and stochastic rows
compared episode by episode) and exits 1 where a deterministic row differs. An exported policy scores as a run does:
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
from muscoord.priority import LOWEST, lower_session_priority
from muscoord.publish import evaluated_runs, publish, unpublished
from muscoord.report import fidelity, replay
from muscoord.report.budgets_at import Margins
from muscoord.report.budgets_at_figure import frames_label
from muscoord.rundir import CONFIG, METRICS

ROOT = Path(__file__).resolve().parent.parent
NAME = "fidelity"  # the first run's: docs/data/fidelity, docs/fidelity.md, docs/img/fidelity.png
PUBLISHED = ROOT / "docs" / "data" / NAME
PAGE = ROOT / "docs" / f"{NAME}.md"
FIGURE = ROOT / "docs" / "img" / f"{NAME}.png"
RUN_NAMES = {"fidelity": "the first run (2026-12-23/24, AVX2 EPYC, lost at MC's 834k)",
             "fidelity2": "the second run (from 2026-12-24, Zen 5 EPYC)"}
REPLAYS = {"fidelity2": "fidelity"}   # run -> the run it repeats number for number (same seeds, fp32)
PACE_WINDOW = 5000  # frames: status reads a step's pace over its runs' last this many


def short_name(name: str) -> str:
    """'the first run' of RUN_NAMES' 'the first run (2026-12-23/24, ...)'; a folder's own name otherwise."""
    return RUN_NAMES[name].split(" (")[0] if name in RUN_NAMES else name


def replayed(source: str | Path, against: str | Path | None) -> tuple[str, list[str]] | None:
    """(the other run's short name, replay.lines) of `source` against the published run `against`, or
    None without one."""
    if against is None:
        return None
    other = short_name(Path(against).name)
    return other, replay.lines(replay.compare(against, source), other)


def published_name(name: str) -> str:
    """`name` where it is one of RUN_NAMES (a published run: its folder, page and figure), else ConfigError."""
    if name not in RUN_NAMES:
        raise ConfigError(f"--name {name!r} is no published run; allowed: "
                         + ", ".join(f"{k} ({v})" for k, v in RUN_NAMES.items()))
    return name


def ablation_runs(runs: Path) -> Path:
    """The folder of the ablations' sweeps: RUNS_ablations, beside RUNS (not inside: a report of RUNS
    would count an ablated MC run as one of MC's own)."""
    return runs.parent / f"{runs.name}_ablations"


# The plan of the second run. 2026-12-24, after the first run's folders were lost with its machine at
# MC's 834k (docs/fidelity.md): MC to 1M on one core; on the other the two ablations the first run had
# not measured, hopper_mass's whole row, MO and FI300 to 300k, then on to 1M. 2026-12-25, after the
# second run's folders were lost too, at MC's 583k (published to 500k, the ablations at 200k): MC
# alone first, on both cores (MC_THREADS), since MC's 1M is what the study lacks; then everything
# else on one core each. The ablations published from the lost folders run again last (they replay).
ABLATIONS_LATER = ("long_horizon",)                     # after MC's 1M, on MC's core
ABLATIONS_AGAIN = ("hopper_mass", "hopper_ctrl_cost")   # published at 200k (2026-12-24/25): then, again
# MC's training on 2 threads, its evaluations on 1 (muscoord/threads.py): every number as on 1 thread,
# 1.5x faster on 2 cores (a pack of 5, 3,000 frames, metrics.csv and results_at/ compared: 2026-12-25)
EVAL_THREADS = 1   # every chain's evaluations, so `publish` writes it into each published config.yaml
MC_THREADS = ("algo.num_threads=2", f"eval.num_threads={EVAL_THREADS}")
# The precision every chain trains in (algo.precision), set by the bf16 learning verdict
# (docs/training.md, The bf16 learning verdict): a run keeps it on any machine (precision.json).
PRECISION = "fp32"


def stages(runs: Path) -> list[dict[str, list[list[str]]]]:
    """The fidelity run's plan: stages one after another, each {chain name: its runners.train
    commands, run one after another}, its chains side by side. 1: "mc": MC to 1M on both cores
    (MC_THREADS). 2, once MC has its 1M: "mc": ABLATIONS_LATER, then ABLATIONS_AGAIN (200k each,
    about 3.7 core-hours each in fp32 on the Zen 5 EPYC); "mo_fi300": MO and FI300 with each of
    fidelity.ROW_ABLATIONS (200k), MO and FI300 to 300k, MO and FI300 on to 1M (an extension)."""
    train = [sys.executable, "-m", "runners.train", "-m", "experiment=fidelity"]
    quiet = ["logger=none", "progress=false", f"algo.precision={PRECISION}"]
    common = quiet + ["algo.num_threads=1", f"eval.num_threads={EVAL_THREADS}"]   # one core each
    ablations = {name: train + ["controller=mc", f"total_frames={fidelity.ABLATION_FRAMES}", *overrides] + common
                 + [f"hydra.sweep.dir={ablation_runs(runs) / name}"]
                 for name, (overrides, _) in fidelity.ABLATIONS.items()}
    rows = [train + ["controller=mo,fi300", f"total_frames={fidelity.ABLATION_FRAMES}",
                     *fidelity.ABLATIONS[name][0]] + common + [f"hydra.sweep.dir={ablation_runs(runs) / name}"]
            for name in fidelity.ROW_ABLATIONS]
    sweep = [f"hydra.sweep.dir={runs}"]
    return [{"mc": [train + ["controller=mc"] + quiet + list(MC_THREADS) + sweep]},
            {"mc": [ablations[name] for name in ABLATIONS_LATER + ABLATIONS_AGAIN],
             "mo_fi300": [*rows, train + ["controller=mo,fi300", "total_frames=300000"] + common + sweep,
                          train + ["controller=mo,fi300"] + common + sweep]}]


def step_status(command: list[str]) -> str:
    """'<the step's overrides>: N runs: d done, p partial (at f1-f2 frames; its pace and when its
    next budgets come), q pending' of one chain command (`stages`), read from its run folders as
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
    shown = [o for o in overrides if o.split("=")[0] not in ("logger", "progress", "algo.num_threads", "eval.num_threads")]
    at_frames = ""
    if partial:
        first, last = partial[0][0], partial[-1][0]
        span = f"{first:,}" if first == last else f"{first:,}–{last:,}"
        at_frames = f" (at {span} frames{eta(partial[0][1].folder, first, partial[0][1].total_frames)})"
    return (f"{' '.join(shown)}: {len(runs)} runs: {count['done']} done, {count['partial']} partial{at_frames}, "
            f"{count['pending']} pending")


def shown_path(path: Path) -> Path:
    """`path` relative to the repository where it lies inside it (how status lines name docs/data/...)."""
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def publish_status(runs: Path, dest: Path) -> str:
    """One line: the finished budgets of RUNS (and RUNS_ablations) that `dest` does not hold yet, or
    that it holds them all."""
    missing = {**unpublished(runs, dest),
               **{(f"{fidelity.ABLATIONS_DIR}/{k[0]}", k[1]): n
                  for k, n in unpublished(ablation_runs(runs), dest / fidelity.ABLATIONS_DIR).items()}}
    shown = shown_path(dest)
    if not missing:
        return f"published: every finished budget is in {shown}"
    what = ", ".join(f"{group} {frames_label(frames)} ({n} run{'s' * (n != 1)})"
                     for (group, frames), n in sorted(missing.items()))
    return f"not yet published into {shown}: {what}; run `publish`"


def recomputed_status(runs: Path, dest: Path) -> str | None:
    """One line: whether the budgets RUNS evaluated that `dest` publishes too are the published ones,
    episode by episode (`replay.compare`: a run started again from frame 0 recomputes them); None
    where they share none."""
    shown = shown_path(dest)
    try:
        found = replay.compare(dest, runs)
    except ConfigError:  # nothing published there, or no run here yet
        return None
    except (OSError, ValueError, AttributeError, KeyError) as err:  # a config.yaml or episodes file unreadable
        return f"recomputed budgets against {shown}: not compared ({type(err).__name__}: {str(err).splitlines()[0]})"
    if not found:
        return None
    each = ", ".join(f"{r.group} {frames_label(r.frames)} "
                     + (f"{r.same['deterministic']} of {r.rows['deterministic']}" if r.replays
                        else "differs: " + (", ".join(r.differing) or "no rows"))
                     for r in found)
    verdict = "the published ones" if all(r.replays for r in found) else "NOT all the published ones"
    return f"recomputed budgets against {shown}: {verdict} (deterministic rows the same: {each})"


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
    """Run `stages(runs)` at nice 19 (and, started by `setsid`, its session's scheduling group at
    nice 19 too: muscoord.priority): a stage's chains side by side, the next stage once every
    command of this one exited 0; the largest exit code of the commands run."""
    runs.mkdir(parents=True, exist_ok=True)
    lower_session_priority()
    children: list[subprocess.Popen] = []
    codes: list[int] = []
    stopping = threading.Event()

    def chain(name: str, commands: list[list[str]]) -> None:
        with open(f"{runs}.{name}.log", "a") as log:
            for command in commands:
                if stopping.is_set():
                    return
                child = subprocess.Popen(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                         preexec_fn=lambda: os.nice(LOWEST))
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
    for stage in stages(runs):
        threads = [threading.Thread(target=chain, args=item) for item in stage.items()]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        if stopping.is_set() or any(codes):
            break
    return max(codes, default=0)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m runners.fidelity", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    trn = sub.add_parser("train", help="start or resume the fidelity run: its stages of runners.train chains at nice 19")
    trn.add_argument("runs", help="the sweep folder, outside the work tree (e.g. $HOME/muscoord-runs/fidelity)")
    trn.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    sta = sub.add_parser("status", help="how far each step of each chain got (from the run folders), and "
                         "which finished budgets are not yet published")
    sta.add_argument("runs", help="the sweep folder the run trains into")
    sta.add_argument("--name", default=None, help="the published run it feeds (default: the folder's name where "
                     f"that is one of {', '.join(RUN_NAMES)}; else no publish line)")
    pub = sub.add_parser("publish", help="copy the run's evaluations and exported policies into the repository")
    pub.add_argument("runs", help="the fidelity sweep folder (hydra.sweep.dir of experiment=fidelity)")
    pub.add_argument("--name", default=NAME, help=f"the run's name: --to's default docs/data/NAME (default {NAME})")
    pub.add_argument("--to", default=None, help="published folder (default docs/data/NAME)")
    page = sub.add_parser("page", help="rebuild docs/fidelity.md's generated block and its figure")
    page.add_argument("--name", default=NAME, help=f"the run's name: the defaults below (default {NAME})")
    page.add_argument("--from", dest="source", default=None, help="published folder (default docs/data/NAME)")
    page.add_argument("--page", default=None, help="the page (default docs/NAME.md)")
    page.add_argument("--figure", default=None, help="the figure (default docs/img/NAME.png)")
    page.add_argument("--against", default=None, help="the published run this one repeats, compared episode by "
                      "episode on the page (default docs/data/<the run NAME repeats>, where it repeats one: "
                      + ", ".join(f"{k} repeats {v}" for k, v in REPLAYS.items()) + ")")
    page.add_argument("--fill-from", default=None, help="a published run whose MO, FI300 (any controller of the "
                      "paper's row) the page shows, labelled as its, where this run has no whole budget of it "
                      "(default: the run NAME repeats, as --against)")
    rep = sub.add_parser("replay", help="does the run replay the one it repeats? every shared budget, episode by "
                         "episode; exit 1 where a deterministic row differs")
    rep.add_argument("--name", default="fidelity2", help="the run's name (default fidelity2)")
    rep.add_argument("--from", dest="source", default=None, help="its published folder (default docs/data/NAME), or "
                     "its run folders (RUNS: each budget a restarted run recomputed)")
    rep.add_argument("--against", default=None, help="the other's (default docs/data/<the run NAME repeats>)")
    defaults = Margins()
    page.add_argument("--margin-success", type=float, default=defaults.success, metavar="POINTS")
    page.add_argument("--margin-return", type=float, default=defaults.normalized_return, metavar="X")
    args = parser.parse_args(argv)
    try:
        if args.command in ("publish", "page", "replay"):
            name = published_name(args.name)
            repeated = ROOT / "docs" / "data" / REPLAYS[name] if name in REPLAYS else None
            defaults = {"to": ROOT / "docs" / "data" / name, "source": ROOT / "docs" / "data" / name,
                        "page": ROOT / "docs" / f"{name}.md", "figure": ROOT / "docs" / "img" / f"{name}.png",
                        "against": repeated, "fill_from": repeated}
            for key, value in defaults.items():
                if getattr(args, key, "absent") is None and value is not None:
                    setattr(args, key, str(value))
        if args.command == "train":
            runs = Path(args.runs).expanduser().resolve()
            if args.dry_run:
                for k, stage in enumerate(stages(runs), 1):
                    for name, commands in stage.items():
                        for command in commands:
                            print(f"{k} {name}: " + " ".join(command[1:]))
                return
            sys.exit(run_chains(runs))
        if args.command == "status":
            runs = Path(args.runs).expanduser().resolve()
            for k, stage in enumerate(stages(runs), 1):
                for name, commands in stage.items():
                    for i, command in enumerate(commands, 1):
                        print(f"stage {k}, {name} {i}/{len(commands)}: {step_status(command)}", flush=True)
            name = args.name or (runs.name if runs.name in RUN_NAMES else None)
            if name is not None:
                dest = ROOT / "docs" / "data" / published_name(name)
                print(publish_status(runs, dest), flush=True)
                recomputed = recomputed_status(runs, dest)
                if recomputed is not None:
                    print(recomputed, flush=True)
            return
        if args.command == "publish":
            runs = Path(args.runs).expanduser()
            # a run's config.yaml is its first start's; every stage evaluates on EVAL_THREADS (stages)
            done = publish(runs, args.to, eval_threads=EVAL_THREADS)
            ablated = ablation_runs(runs.resolve())
            if ablated.is_dir() and evaluated_runs(ablated):  # one has a budget: runs only started do not count
                done += publish(ablated, Path(args.to) / fidelity.ABLATIONS_DIR, eval_threads=EVAL_THREADS)
            print(f"{args.to}: {len(done)} runs published (config.yaml, results_at/, policy.pt)")
        elif args.command == "replay":
            if args.against is None:
                raise ConfigError(f"--name {args.name} repeats no run: give --against DIR, a published folder")
            found = replay.compare(args.against, args.source)
            print("\n".join(replay.lines(found, short_name(Path(args.against).name))))
            sys.exit(0 if found and all(r.replays for r in found) else 1)
        else:
            margins = Margins(args.margin_success, args.margin_return)
            table, tables = fidelity.read(args.source), fidelity.read_ablation_tables(args.source)
            borrowed = {}
            if args.fill_from is not None:
                table, borrowed = fidelity.fill(table, fidelity.read(args.fill_from),
                                                short_name(Path(args.fill_from).name))
            fidelity.write_page(table, Path(args.page), Path(args.figure), margins,
                                ablated=fidelity.mc_ablations(tables),
                                replayed=replayed(args.source, args.against),
                                ablated_rows=fidelity.row_ablations(tables), borrowed=borrowed)
            budgets = ", ".join(f"{fidelity.controller_label(t, borrowed)} {len(s.budgets)} budget{'s' * (len(s.budgets) != 1)}"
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
