"""torch's intra-op threads: set for a block and restored after (`torch_threads`), and the count a
run's evaluations compute on (`eval_threads`).

The actor's matmuls round differently with the thread count, so an evaluation on 2 threads gives
other last digits than one on 1 thread of the same policy. Training does not (measured,
2026-12-25, Zen 5 EPYC: a pack of 5 trained 3,000 frames on 1 and on 2 threads wrote the same
train and loss columns of metrics.csv, only its evaluation columns differed). So a run can train on
two threads (algo.num_threads=2, 1.5x faster there) and evaluate on one (eval.num_threads=1), and
then computes every number as a run on one thread does.
"""

from __future__ import annotations

from contextlib import contextmanager

import torch


@contextmanager
def torch_threads(threads: int | None):
    """Within it, torch's intra-op threads = `threads` (None or 0: left as they are); the count
    before is restored after."""
    before = torch.get_num_threads()
    if threads:
        torch.set_num_threads(int(threads))
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


def eval_threads(cfg) -> int | None:
    """The torch threads a run's evaluations compute on: eval.num_threads, else algo.num_threads
    (a run saved before eval.num_threads existed has none); None: as they are."""
    threads = cfg.eval.get("num_threads", None)
    return int(threads) if threads else cfg.algo.get("num_threads", None)
