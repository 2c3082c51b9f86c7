"""Does one published run replay another? Every budget both have, its evaluations row for row.

    found = compare(first, second)    # [Replay]: per run group (controller, or an ablation) and shared budget
    lines(found, "the first run")     # the table on docs/fidelity2.md
    all(r.replays for r in found)     # every deterministic row of every shared budget is the same

Two runs of one experiment with the same seeds in fp32 make the same computation (measured on an
AVX2 and an AVX-512 CPU, docs/fidelity2.md), so their full evaluations' deterministic rows
(results_at/<frames>.episodes.csv, policy "deterministic": return, success, speed, length of each
of the 100 episodes) match to the last digit. The stochastic rows are counted too but are not part
of the verdict: torch's softplus kernels round differently between CPUs, so sampled actions drift.
Runs are paired by their path below the published folder (the same controller and seed folder),
episodes by (policy, episode). Torch-free, as the rest of muscoord.report.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

from muscoord.config import ConfigError
from muscoord.report import grid
from muscoord.report.budgets_at_figure import frames_label
from muscoord.report.fidelity import ABLATIONS_DIR   # <published>/ablations/<name>/...
from muscoord.rundir import CONFIG, RESULTS_AT

POLICIES = ("deterministic", "stochastic")


@dataclass(frozen=True)
class Replay:
    """One run group (a controller's seeds, or an ablation's) at one budget both runs evaluated.
    rows / same: per policy, the episodes in either run and those equal in every column;
    differing: 'seed k (same of rows)' for each seed whose deterministic rows differ."""

    group: str                      # its label: "MC", "MC, ablation hopper_mass"
    frames: int
    seeds: int                      # seeds with this budget in both runs
    rows: dict[str, int]            # policy -> episodes
    same: dict[str, int]            # policy -> episodes equal in every column
    differing: tuple[str, ...]

    @property
    def replays(self) -> bool:
        """True when every deterministic episode of every shared seed is the same in both runs."""
        return self.seeds > 0 and self.rows["deterministic"] > 0 and not self.differing


def _episodes(path: Path) -> dict[tuple[str, str], dict[str, str]]:
    """{(policy, episode): the row} of one results_at/<frames>.episodes.csv, the values as written."""
    with path.open(newline="") as f:
        return {(r["policy"], r["episode"]): r for r in csv.DictReader(f)}


def _runs(dest: Path) -> dict[str, tuple[str, int]]:
    """{run folder relative to dest: (its group label, its seed)} of every published run below dest."""
    out = {}
    for config in sorted(dest.rglob(CONFIG)):
        rel = config.parent.relative_to(dest)
        cfg = OmegaConf.load(config)
        label = grid.label(str(cfg.controller.tag))
        if rel.parts[0] == ABLATIONS_DIR:
            label += f", ablation {rel.parts[1]}"
        out[rel.as_posix()] = (label, int(cfg.seed))
    return out


def compare(first: str | Path, second: str | Path) -> list[Replay]:
    """The budgets that `second`'s runs share with the same runs of `first` (both published folders,
    muscoord.publish's layout), compared episode by episode; ordered by group, then frames."""
    first, second = Path(first), Path(second)
    theirs, ours = _runs(first), _runs(second)
    if not theirs or not ours:
        raise ConfigError(f"no published run (config.yaml) below {first if not theirs else second}")
    cells: dict[tuple[str, int], list[tuple[int, dict, dict]]] = {}
    for rel, (label, seed) in ours.items():
        if rel not in theirs:
            continue
        for f in sorted((second / rel / RESULTS_AT).glob("*.episodes.csv")):
            other = first / rel / RESULTS_AT / f.name
            if other.is_file():
                frames = int(f.name.split(".")[0])
                cells.setdefault((label, frames), []).append((seed, _episodes(other), _episodes(f)))
    found = []
    for (label, frames), pairs in sorted(cells.items()):
        rows = dict.fromkeys(POLICIES, 0)
        same = dict.fromkeys(POLICIES, 0)
        differing = []
        for seed, a, b in sorted(pairs, key=lambda p: p[0]):
            for policy in POLICIES:
                keys = {k for k in a.keys() | b.keys() if k[0] == policy}
                equal = sum(a.get(k) == b.get(k) for k in keys)
                rows[policy] += len(keys)
                same[policy] += equal
                if policy == "deterministic" and equal < len(keys):
                    differing.append(f"seed {seed} ({equal} of {len(keys)})")
        found.append(Replay(label, frames, len(pairs), rows, same, tuple(differing)))
    return found


def lines(found: list[Replay], other: str) -> list[str]:
    """A markdown table of `compare`'s result against `other` (a name: "the first run"), one row per
    group and budget, and a line saying whether every shared budget replays."""
    if not found:
        return [f"No budget shared with {other} yet."]
    out = [f"Each budget both runs evaluated, episode by episode against {other} (the same seed folder, "
           "policy and episode; every column as written): *replays* when every deterministic row of every "
           "seed is the same. Stochastic rows are counted but may differ between CPUs (sampled actions).", "",
           "| runs | frames | seeds | deterministic rows the same | stochastic rows the same | replays |",
           "|---|---|---|---|---|---|"]
    for r in found:
        verdict = "yes" if r.replays else ("no: " + ", ".join(r.differing) if r.differing else "no")
        out.append(f"| {r.group} | {frames_label(r.frames)} | {r.seeds} | {r.same['deterministic']} of "
                   f"{r.rows['deterministic']} | {r.same['stochastic']} of {r.rows['stochastic']} | {verdict} |")
    n = sum(r.replays for r in found)
    out += ["", f"{n} of {len(found)} shared budgets replay {other}." if n < len(found)
            else f"Every shared budget ({len(found)}) replays {other}."]
    return out
