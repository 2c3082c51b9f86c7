"""Report a sweep: `python -m runners.report outputs/sweeps [more dirs ...] [--out DIR]`.

Collects every training run (a folder with a run's config.yaml) at any depth below the
given folders and writes tables (Markdown, LaTeX, CSV), robust statistics, rliable's
aggregate and performance-profile figures, the final scores for rliable (scores.npz) and
marl-eval (marl_eval.json), learning curves and the list of missing, failed,
crashed-at-start and corrupt runs (metrics.csv frames that repeat or go back) into DIR
(default <first dir>/report); DIR/README.md says how to read them. Exit code 2 when a folder is absent or holds no run.
`--interim`: the full evaluations at budgets (budgets_at.md) also count unfinished runs, at
the budgets they have passed, e.g. halfway through a 300k budget study.
`--margin-success 5 --margin-return 0.03`: a cell is *settled* at its largest budget when the
95 % CI of the change from the budget before lies inside these margins (budgets_at.md says how).
"""

from __future__ import annotations

import argparse
import sys

from muscoord.report import NoRunsError, build_report
from muscoord.report.budgets_at import Margins


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m runners.report", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dirs", nargs="+", help="sweep or run folders to collect runs below")
    parser.add_argument("--out", default=None, help="report folder (default: <first dir>/report)")
    parser.add_argument("--interim", action="store_true",
                        help="budgets_at.md/.csv also count unfinished runs' results_at/ evaluations (the budgets "
                             "they have passed), said at the page's top; the rest counts finished runs only")
    defaults = Margins()
    parser.add_argument("--margin-success", type=float, default=defaults.success, metavar="POINTS",
                        help="settled: the change's 95%% CI inside ±POINTS of success rate (default %(default)g)")
    parser.add_argument("--margin-return", type=float, default=defaults.normalized_return, metavar="X",
                        help="settled: ... and inside ±X of normalized return (default %(default)g)")
    args = parser.parse_args(argv)
    try:
        margins = Margins(args.margin_success, args.margin_return)
    except ValueError as err:
        parser.error(str(err))
    try:
        summary = build_report(args.dirs, args.out, interim=args.interim, margins=margins)
    except NoRunsError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(summary.out)
    print(summary.line())
    return summary


if __name__ == "__main__":
    main()
