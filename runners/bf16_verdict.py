"""The bf16 learning verdict: train it, publish it, read it.

    python -m runners.bf16_verdict train $HOME/muscoord-runs/bf16_verdict     # start or resume, nice 19
    python -m runners.bf16_verdict publish $HOME/muscoord-runs/bf16_verdict   # -> docs/data/bf16_verdict/
    python -m runners.bf16_verdict report                                     # the verdict, from docs/data

`train RUNS` runs experiment=bf16_verdict into RUNS (4 packs of 5 seeds, fp32 and bf16, each
pack a process at nice 19 with one torch thread, two at a time: fp32's packs, then bf16's; four
at once on 2 cores did 30 % less work in all); the same command resumes every pack where it
stopped. Only meaningful on a CPU with native bf16
(avx512_bf16 or amx_bf16) or CUDA. `publish RUNS [--to DIR]` copies each run's config.yaml and
full evaluations (results_at/, a few KB each; no policy, no checkpoint) into DIR (default
docs/data/bf16_verdict). `report [--from DIR] [--success-margin P] [--return-margin R]` prints the
paired comparison and the verdict (muscoord.report.bf16_verdict) as markdown, from DIR/fp32 and
DIR/bf16 alone, so a fresh clone reproduces docs/training.md's numbers.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from muscoord.config import ConfigError
from muscoord.priority import LOWEST, lower_session_priority
from muscoord.publish import publish
from muscoord.report import bf16_verdict

ROOT = Path(__file__).resolve().parent.parent
PUBLISHED = ROOT / "docs" / "data" / "bf16_verdict"


def train_command(runs: Path) -> list[str]:
    """The multirun that trains (or resumes) the verdict into `runs`: its four packs, two at a time."""
    return [sys.executable, "-m", "runners.train", "-m", "experiment=bf16_verdict", "hydra/launcher=joblib",
            "hydra.launcher.n_jobs=2", "algo.num_threads=1", "logger=none", "progress=false",
            f"hydra.sweep.dir={runs}"]


def read(folder: Path) -> tuple[dict, dict]:
    """(fp32's, bf16's) evaluations below folder/fp32 and folder/bf16 (bf16_verdict.load)."""
    trees = [folder / p for p in bf16_verdict.PRECISIONS]
    missing = [str(t) for t in trees if not t.is_dir()]
    if missing:
        raise ConfigError(f"{', '.join(missing)} not found: give the folder that holds fp32/ and bf16/ "
                          f"(the verdict's sweep folder, or {PUBLISHED.relative_to(ROOT)})")
    return bf16_verdict.load(trees[0]), bf16_verdict.load(trees[1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m runners.bf16_verdict", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    trn = sub.add_parser("train", help="start or resume the verdict's four packs at nice 19")
    trn.add_argument("runs", help="the sweep folder, outside the work tree (e.g. $HOME/muscoord-runs/bf16_verdict)")
    trn.add_argument("--dry-run", action="store_true", help="print the command, run nothing")
    pub = sub.add_parser("publish", help="copy the runs' evaluations into the repository")
    pub.add_argument("runs", help="the verdict's sweep folder")
    pub.add_argument("--to", default=str(PUBLISHED), help=f"default {PUBLISHED.relative_to(ROOT)}")
    rep = sub.add_parser("report", help="the paired comparison and the verdict, as markdown")
    rep.add_argument("--from", dest="source", default=str(PUBLISHED), help="the folder with fp32/ and bf16/")
    rep.add_argument("--success-margin", type=float, default=bf16_verdict.MARGINS.success, help="points")
    rep.add_argument("--return-margin", type=float, default=bf16_verdict.MARGINS.normalized_return)
    args = parser.parse_args(argv)
    try:
        if args.command == "train":
            command = train_command(Path(args.runs).resolve())
            if args.dry_run:
                print(" ".join(command))
                return
            lower_session_priority()   # started by setsid: the session's scheduling group at nice 19 too
            sys.exit(subprocess.call(command, cwd=ROOT, preexec_fn=lambda: os.nice(LOWEST)))
        if args.command == "publish":
            for p in bf16_verdict.PRECISIONS:
                done = publish(Path(args.runs) / p, Path(args.to) / p, policies=False)
                print(f"{p}: {len(done)} runs published into {Path(args.to) / p}")
            return
        margins = bf16_verdict.Margins(args.success_margin, args.return_margin)
        print(bf16_verdict.markdown(*read(Path(args.source)), margins))
    except (ConfigError, ValueError) as e:
        sys.exit(f"error: {e}")


if __name__ == "__main__":
    main()
