"""Hydra's basic sweeper, checking every job's config before the first job is launched.

`python -m runners.train -m freq=20,7` used to train the 20 Hz job to its end and only
then refuse freq=7; one bad value among a joblib sweep's jobs stopped the others midway.
This sweeper composes every job as Hydra's basic sweeper does (the same jobs, the same
order) and asks muscoord.sweep.refusals about them all: any refusal, and the sweep stops
before anything is written, one `error:` line per refused job and exit code 2, as a
refused single run. Otherwise it is BasicSweeper: every launcher (basic, joblib,
submitit) and every experiment's hydra.sweeper.params work as before.
"""

from __future__ import annotations

import sys
from typing import Any, List, Sequence

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser

from muscoord.sweep import refusal_summary, refusals

EXIT_REFUSED = 2  # runners.train's code for a refused config


class CheckedSweeper(BasicSweeper):
    _checked = False  # set once `sweep` has composed and checked every job

    def sweep(self, arguments: List[str]) -> Any:
        parser = OverridesParser.create(config_loader=self.hydra_context.config_loader)
        overrides = parser.parse_overrides([*self._parse_config(), *arguments])
        jobs = [list(job) for batch in self.split_arguments(overrides, None) for job in batch]
        lines = refusals(jobs, lambda job: self.hydra_context.config_loader.load_sweep_config(self.config, job))
        if lines:
            for line in [*lines, refusal_summary(len(lines), len(jobs))]:
                print(f"error: {line}", file=sys.stderr)
            sys.exit(EXIT_REFUSED)
        self._checked = True
        return super().sweep(arguments)

    def validate_batch_is_legal(self, batch: Sequence[Sequence[str]]) -> None:
        if not self._checked:
            super().validate_batch_is_legal(batch)
