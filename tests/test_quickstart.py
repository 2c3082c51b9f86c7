"""The home page's quick start is a test (issue 29 item 3).

The bash block below `<!-- quick-start: ... -->` on docs/index.md (the smoke grid, its
listing with `runners.grid ... --summary`, its report) runs as written, by bash, in an empty
folder, with `python` this interpreter. It is also the suite's one real packed grid (it was
tests/test_grid.py's, at a smaller budget): every member trains in its solo folder, and the
launch run again writes nothing. About a minute on 2 cores, and ~20 s for the rerun.
"""

from __future__ import annotations

import csv
import json
import os
import re
import stat
import subprocess
import sys
from pathlib import Path

from muscoord.grid import grid_jobs, grid_runs

ROOT = Path(__file__).resolve().parent.parent
MARK = "<!-- quick-start:"


def quick_start() -> str:
    """The text of the fence right below the quick-start mark of docs/index.md."""
    text = (ROOT / "docs" / "index.md").read_text()
    assert text.count(MARK) == 1, "docs/index.md must mark its quick start once"
    found = re.search(re.escape(MARK) + r"[^\n]*-->\n```bash\n(.*?)\n```", text, re.S)
    assert found, "the quick-start mark of docs/index.md must stand right above a ```bash fence"
    return found.group(1)


def files_of(root: Path) -> dict:
    """Every file below root: (size, mtime_ns, content) by path."""
    return {p: (p.stat().st_size, p.stat().st_mtime_ns, p.read_bytes()) for p in root.rglob("*") if p.is_file()}


def shell(script: str, cwd: Path, bin_dir: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}", "WANDB_MODE": "disabled"}
    return subprocess.run(["bash", "-euo", "pipefail", "-c", script], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=900)


def test_the_quick_start_block_runs_as_written(tmp_path):
    block = quick_start()
    commands = [line.split("#")[0].split() for line in block.splitlines() if line.split("#")[0].strip()]
    assert commands == [
        ["python", "-m", "runners.train", "-m", "experiment=smoke_grid", "hydra/launcher=joblib"],
        ["python", "-m", "runners.grid", "experiment=smoke_grid", "--summary"],
        ["python", "-m", "runners.report", "outputs/smoke"],
    ], block
    bin_dir = tmp_path / "bin"  # `python` is this interpreter (a venv's too), whatever PATH holds
    bin_dir.mkdir()
    (bin_dir / "python").write_text(f'#!/bin/sh\nexec "{sys.executable}" "$@"\n')
    (bin_dir / "python").chmod(stat.S_IRWXU)
    cwd = tmp_path / "work"
    cwd.mkdir()

    done = shell(block, cwd, bin_dir)
    assert done.returncode == 0, done.stderr[-3000:]
    lines = done.stdout.splitlines()
    assert "smoke_grid: 4 jobs (4 packs), 8 runs: 8 done, 0 partial, 0 pending" in lines, done.stdout[-2000:]
    assert lines[-2:] == ["outputs/smoke/report", "8 runs found: 8 finished, 0 failed, 0 unfinished, 0 crashed at "
                          "start, 0 corrupt; 0 grid points without a run folder"], done.stdout[-2000:]
    assert (cwd / "outputs/smoke/report/README.md").is_file()

    # every member of each pack trained in the folder its solo run would use
    runs = grid_runs("smoke_grid", grid_jobs("smoke_grid"))
    assert len(runs) == 8
    for run in runs:
        folder = cwd / run.folder
        results = json.loads((folder / "results.json").read_text())
        assert results["seed"] == run.seed and results["episodes"] == 4  # conf/experiment/smoke_grid.yaml
        saved = (folder / "config.yaml").read_text()
        assert f"seed: {run.seed}\n" in saved and "total_frames: 400\n" in saved
        assert (cwd / run.pack / "pack.log").exists()  # the pack's own record, beside its members
        with (folder / "metrics.csv").open() as f:
            last = list(csv.DictReader(f))[-1]
        assert last["frames"] == "400" and float(last["loss_qvalue"]) > 0  # it learned past its warm-up
    assert sorted(p.name for p in (cwd / "outputs/smoke/monoped/nominal/10hz/fi300").iterdir()) == \
        ["seed0", "seed1", "seeds0-1"]

    # the launch again: every member skipped, no file written, touched or added
    sweep = cwd / "outputs/smoke"
    before = {p: v for p, v in files_of(sweep).items() if p.name != "multirun.yaml" and "report" not in p.parts}
    again = shell(block.splitlines()[0], cwd, bin_dir)
    assert again.returncode == 0, again.stderr[-2000:]
    after = {p: v for p, v in files_of(sweep).items() if p.name != "multirun.yaml" and "report" not in p.parts}
    assert after == before
    assert (again.stdout + again.stderr).count("is complete (results.json present): nothing to do") == 8

