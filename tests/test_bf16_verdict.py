"""The bf16 learning verdict (muscoord.report.bf16_verdict, runners.bf16_verdict): the paired
difference bf16 - fp32 and its three outcomes on synthetic evaluations, and the experiment's grid."""

import json
from pathlib import Path

import numpy as np
import pytest

from muscoord import hardware
from muscoord.publish import publish
from muscoord.report import bf16_verdict as bv
from runners import bf16_verdict as runner

CELL = Path("monoped") / "substituted" / "5hz" / "mc"


def write_tree(root: Path, precision: str, success: dict[int, list[float]], ret: dict[int, list[float]],
               budgets=(50000, 100000)) -> None:
    """root/<precision>/<cell>/seed<s>/results_at/<frames>.json with the given per-seed values
    (success in [0, 1]), one list entry per budget, and a config.yaml beside."""
    for seed in success:
        folder = root / precision / CELL / f"seed{seed}"
        (folder / "results_at").mkdir(parents=True)
        (folder / "config.yaml").write_text(f"seed: {seed}\nalgo:\n  precision: {precision}\n")
        for i, frames in enumerate(budgets):
            (folder / "results_at" / f"{frames}.json").write_text(json.dumps(
                {"success_rate": success[seed][i], "normalized_return_mean": ret[seed][i], "seed": seed}))
            (folder / "results_at" / f"{frames}.episodes.csv").write_text("episode,return\n0,1.0\n")


def trees(tmp_path, fp32_s, bf16_s, fp32_r, bf16_r):
    """Synthetic verdict trees from per-seed arrays at 100k (50k: the same values halved)."""
    def of(values):
        return {s: [v / 2, v] for s, v in enumerate(values)}
    write_tree(tmp_path, "fp32", of(fp32_s), of(fp32_r))
    write_tree(tmp_path, "bf16", of(bf16_s), of(bf16_r))
    return runner.read(tmp_path)


rng = np.random.default_rng(0)
SPREAD_S = rng.uniform(0.2, 0.9, 10)   # seeds' own success, far apart
SPREAD_R = rng.uniform(0.3, 0.7, 10)


def test_a_tight_equal_pair_is_alike(tmp_path):
    fp32, bf16 = trees(tmp_path, SPREAD_S, SPREAD_S + rng.normal(0, 0.01, 10),
                       SPREAD_R, SPREAD_R + rng.normal(0, 0.005, 10))
    changes = bv.compare(fp32, bf16, 100000)
    assert changes["success"].n == 10 and abs(changes["success"].value) < 2.0  # in points
    assert bv.verdict(changes) == bv.ALIKE


def test_bf16_clearly_lower_differs(tmp_path):
    fp32, bf16 = trees(tmp_path, SPREAD_S, SPREAD_S - 0.2 + rng.normal(0, 0.02, 10), SPREAD_R, SPREAD_R)
    changes = bv.compare(fp32, bf16, 100000)
    assert changes["success"].high < 0 and changes["success"].value == pytest.approx(-20, abs=3)
    assert bv.metric_verdict(changes["normalized_return"], 0.05) == bv.ALIKE
    assert bv.verdict(changes) == bv.DIFFERS


def test_noisy_seeds_leave_it_undecided(tmp_path):
    # the two precisions unrelated seed by seed: the paired CI holds 0 and is wider than ±10 points
    fp32, bf16 = trees(tmp_path, SPREAD_S, SPREAD_S[::-1], SPREAD_R, SPREAD_R)
    changes = bv.compare(fp32, bf16, 100000)
    assert changes["success"].low < -10 < 0 < 10 < changes["success"].high
    assert bv.verdict(changes) == bv.UNDECIDED


def test_the_difference_is_paired_by_seed(tmp_path):
    # bf16 has seeds 0-4 only: the difference is over those five, not against fp32's ten
    write_tree(tmp_path, "fp32", {s: [0.1, 0.1 * s] for s in range(10)}, {s: [0.1, 0.2] for s in range(10)})
    write_tree(tmp_path, "bf16", {s: [0.1, 0.1 * s + 0.05] for s in range(5)}, {s: [0.1, 0.2] for s in range(5)})
    fp32, bf16 = runner.read(tmp_path)
    c = bv.compare(fp32, bf16, 100000)["success"]
    assert c.n == 5 and c.value == pytest.approx(5.0) and c.low == pytest.approx(5.0)


def test_the_report_names_budgets_seeds_and_the_verdict(tmp_path, capsys):
    trees(tmp_path, SPREAD_S, SPREAD_S - 0.2, SPREAD_R, SPREAD_R)
    runner.main(["report", "--from", str(tmp_path)])
    out = capsys.readouterr().out
    assert "| 50k | success (%) | 10 |" in out and "| 100k | normalized return | 10 |" in out
    assert "| 9 |" in out and "**Verdict at 100k: differs.**" in out
    # a margin wider than the measured difference (its CI included) reads it alike
    runner.main(["report", "--from", str(tmp_path), "--success-margin", "30"])
    assert "**Verdict at 100k: alike.**" in capsys.readouterr().out


def test_a_missing_tree_is_one_clear_line(tmp_path):
    (tmp_path / "fp32").mkdir()
    with pytest.raises(SystemExit) as e:
        runner.main(["report", "--from", str(tmp_path)])
    assert "bf16 not found" in str(e.value) and "fp32/ and bf16/" in str(e.value)
    with pytest.raises(SystemExit) as e:
        runner.main(["report", "--from", str(tmp_path), "--return-margin", "0"])
    assert "margin for normalized_return must be a positive number, got 0.0" in str(e.value)


def test_publish_without_policies_copies_evaluations_and_config_only(tmp_path):
    write_tree(tmp_path / "runs", "fp32", {0: [0.1, 0.2]}, {0: [0.3, 0.4]})
    done = publish(tmp_path / "runs" / "fp32", tmp_path / "pub", policies=False)
    member = tmp_path / "pub" / CELL / "seed0"
    assert done == [member]
    assert sorted(str(p.relative_to(member)) for p in member.rglob("*") if p.is_file()) == [
        "config.yaml", "results_at/100000.episodes.csv", "results_at/100000.json",
        "results_at/50000.episodes.csv", "results_at/50000.json"]


def test_the_experiment_is_four_packs_of_five_paired_seeds():
    from muscoord.grid import grid_jobs, grid_runs
    jobs = grid_jobs("bf16_verdict", [])
    runs = grid_runs("bf16_verdict", jobs, ["hydra.sweep.dir=/tmp/v"])
    assert len(jobs) == 4 and len(runs) == 20
    folders = {str(r.folder) for r in runs}
    for p in ("fp32", "bf16"):
        assert {f"/tmp/v/{p}/{CELL}/seed{s}" for s in range(10)} <= folders
    assert {r.total_frames for r in runs} == {100000}
    assert "hydra.sweep.dir=/x" in runner.train_command(Path("/x"))


def test_the_docs_show_what_the_committed_files_read(capsys):
    """docs/training.md's verdict tables are what `runners.bf16_verdict report` makes of docs/data/bf16_verdict."""
    if not runner.PUBLISHED.is_dir():
        pytest.skip("the verdict is not published")
    runner.main(["report"])
    out = capsys.readouterr().out.strip()
    assert out in (runner.ROOT / "docs" / "training.md").read_text()
    verdict = out.rsplit("**Verdict at ", 1)[1].split(": ", 1)[1].split(".**")[0]
    assert hardware.BF16_VERDICT == verdict   # auto follows the committed verdict
