"""The report's page of the full evaluations at budgets (issue 19 item 4): results_at/<frames>.json ->
budgets_at.md/.csv/.png (muscoord.report.budgets_at)."""

import csv
import difflib
import json
import shutil

import pytest
from omegaconf import OmegaConf

from muscoord.report import build_report, find_runs
from muscoord.report.budgets_at import FILES, LEARNERS_CSV, Margins, Series, settled

BUDGETS = (100, 200, 300)
# (controller, algo): {budget: (success, normalized return)} of seed 0; seed s adds OFFSET[s] to both
LEVELS = {
    ("mc", None): {100: (0.2, 0.3), 200: (0.8, 0.7), 300: (0.8, 0.7)},           # settled: equal at 200, 300
    ("fi300", None): {100: (0.1, 0.2), 200: (0.3, 0.4), 300: (0.6, 0.65)},       # a clear rise: not settled
    ("mc", "sb3_sac"): {100: (0.1, 0.2), 200: (0.4, 0.45), 300: (0.5, 0.5)},     # the other learner, lower
}
OFFSET = {0: 0.0, 1: 0.05, 2: 0.1}


def result(frames, success, ret, algo=None):
    res = {"episodes": 100, "success_rate": success, "normalized_return_mean": ret, "normalized_return_std": 0.05,
           "forward_speed_mean": 1.0, "stochastic_success_rate": success / 2,
           "stochastic_normalized_return_mean": ret / 2, "stochastic_forward_speed_mean": 0.5,
           "total_frames": frames, "task": "monoped", "obs": "nominal", "freq": 3}
    if algo is not None:
        res["algo"] = algo
    return res


def write_run(root, ctrl, seed, algo=None, obs="nominal", budgets=BUDGETS, at=True):
    """A finished run folder (total_frames 300) with results_at/<b>.json for `budgets` (at=False: none, an
    older run); results.json = results_at/300.json."""
    folder = root / obs / f"{ctrl}{'-' + algo if algo else ''}" / f"seed{seed}"
    folder.mkdir(parents=True)
    cfg = {"task": {"name": "monoped"}, "controller": {"tag": ctrl}, "obs": {"name": obs}, "freq": 3, "seed": seed,
           "total_frames": 300, "eval": {"at_frames": list(budgets)}, "algo": {"name": algo or "sac"}}
    OmegaConf.save(OmegaConf.create(cfg), folder / "config.yaml")
    levels = {b: (s + OFFSET[seed], r + OFFSET[seed]) for b, (s, r) in LEVELS[(ctrl, algo)].items()}
    with (folder / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frames", "eval_normalized_return", "eval_success_rate"])
        for b in BUDGETS:
            w.writerow([b, levels[b][1], levels[b][0]])
    (folder / "results.json").write_text(json.dumps(result(300, *levels[300], algo)))
    if at:
        add_results_at(folder, ctrl, seed, algo, budgets)
    return folder


def add_results_at(folder, ctrl, seed, algo=None, budgets=BUDGETS):
    (folder / "results_at").mkdir()
    for b in budgets:
        s, r = LEVELS[(ctrl, algo)][b]
        (folder / "results_at" / f"{b}.json").write_text(json.dumps(result(b, s + OFFSET[seed], r + OFFSET[seed],
                                                                            algo)))
        (folder / "results_at" / f"{b}.episodes.csv").write_text("policy,episode\n")  # not read by the report


def write_grid(root, at=True):
    for ctrl, algo in LEVELS:
        for seed in OFFSET:
            # fi300 seed 2 was evaluated at 200 and 300 only: n 2 at 100
            budgets = BUDGETS[1:] if (ctrl, seed) == ("fi300", 2) else BUDGETS
            write_run(root, ctrl, seed, algo, budgets=budgets, at=at)


def rows_of(path):
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("budgets_at")
    write_grid(root / "runs")
    return root, build_report([root / "runs"], root / "out")


def test_runs_read_their_results_at(report, tmp_path):
    root, _ = report
    runs = find_runs(root / "runs")
    mc0 = next(r for r in runs if (r.controller, r.algo, r.seed) == ("mc", "sac", 0))
    assert sorted(mc0.results_at) == [100, 200, 300] and mc0.results_at[200]["success_rate"] == 0.8
    assert mc0.results_at[300] == json.loads((mc0.path / "results.json").read_text())
    assert mc0.results_at_errors == []
    plain = write_run(tmp_path, "mc", 0, at=False)
    (run,) = find_runs(plain)
    assert run.results_at == {} and run.results_at_errors == []


def test_csv_means_n_and_cis(report):
    root, _ = report
    rows = {(r["controller"], int(r["frames"])): r for r in rows_of(root / "out" / "budgets_at.csv")}
    assert set(rows) == {(c, b) for c in ("mc", "fi300", "mc@sb3_sac") for b in BUDGETS}
    mc = rows[("mc", 200)]
    assert (mc["task"], mc["freq"], mc["condition"], mc["seeds"], mc["success_n"]) == ("monoped", "3", "nominal",
                                                                                        "3", "3")
    assert float(mc["success"]) == pytest.approx(85.0)                   # mean of 80, 85, 90 (%)
    assert float(mc["normalized_return"]) == pytest.approx(0.75)         # mean of 0.70, 0.75, 0.80
    assert float(mc["stochastic_success"]) == pytest.approx(42.5) and float(mc["forward_speed"]) == 1.0
    for r in rows.values():
        for m in ("success", "normalized_return", "stochastic_success", "stochastic_normalized_return"):
            assert float(r[f"{m}_ci_low"]) <= float(r[m]) <= float(r[f"{m}_ci_high"]), (r["controller"], m)
    assert float(mc["success_ci_low"]) > 80.0 - 1e-9 and float(mc["success_ci_high"]) < 90.0 + 1e-9
    fi100 = rows[("fi300", 100)]                                         # seed 2 has no 100-frame evaluation
    assert (fi100["seeds"], fi100["success_n"]) == ("2", "2")
    assert float(fi100["success"]) == pytest.approx(12.5)                # mean of 10, 15
    assert fi100["previous_frames"] == "" and fi100["success_change"] == "" and fi100["settled"] == ""
    fi200 = rows[("fi300", 200)]
    assert fi200["previous_frames"] == "100" and fi200["success_change_n"] == "2"     # seeds 0, 1 paired
    assert float(fi200["success_change"]) == pytest.approx(20.0)
    assert float(fi200["normalized_return_change"]) == pytest.approx(0.2)
    sb3 = rows[("mc@sb3_sac", 300)]
    assert float(sb3["success"]) == pytest.approx(55.0) and sb3["seeds"] == "3"


def test_settled_flag(report):
    root, _ = report
    rows = {(r["controller"], int(r["frames"])): r for r in rows_of(root / "out" / "budgets_at.csv")}
    mc, fi = rows[("mc", 300)], rows[("fi300", 300)]
    assert mc["settled"] == "settled"                                    # equal values at 200 and 300
    assert float(mc["success_change"]) == 0.0 and float(mc["success_change_ci_low"]) == 0.0
    assert float(mc["normalized_return_change_ci_high"]) == 0.0
    assert fi["settled"] == "rising"                                     # +30 pp, +0.25 for every seed
    assert float(fi["success_change"]) == pytest.approx(30.0) and float(fi["success_change_ci_low"]) > 0
    assert float(fi["normalized_return_change"]) == pytest.approx(0.25) and fi["normalized_return_change_n"] == "3"
    assert rows[("mc", 200)]["settled"] == ""                            # only on the largest budget's row
    text = (root / "out" / "budgets_at.md").read_text()
    assert ("| 3 Hz nominal | MC | 200 → 300 | settled | +0.0 [0.0, 0.0] (n 3): settled "
            "| +0.000 [0.000, 0.000] (n 3): settled |") in text
    assert "| 3 Hz nominal | FI300 | 200 → 300 | rising | +30.0 [30.0, 30.0] (n 3): rising |" in text


def test_settled_is_na_with_one_budget_or_one_paired_seed():
    one_budget = Series("monoped", 3, "nominal", "mc", {300: {"a": {"success": 50.0, "normalized_return": 0.5}}})
    assert settled(one_budget)[0] == "n/a"
    one_pair = Series("monoped", 3, "nominal", "mc", {
        200: {"a": {"success": 50.0, "normalized_return": 0.5}},
        300: {"a": {"success": 60.0, "normalized_return": 0.6}, "b": {"success": 70.0, "normalized_return": 0.7}}})
    flag, changes = settled(one_pair)
    assert flag == "n/a" and changes["success"].n == 1 and changes["success"].low is None
    mixed = Series("monoped", 3, "nominal", "mc", {
        200: {"a": {"success": 50.0, "normalized_return": 0.5}, "b": {"success": 60.0, "normalized_return": 0.5}},
        300: {"a": {"success": 60.0, "normalized_return": 0.5}, "b": {"success": 50.0, "normalized_return": 0.5}}})
    assert settled(mixed)[0] == "not yet known"                          # changes +10 and -10: holds 0, too wide


def _series(changes_success, changes_return, before=(50.0, 0.5)):
    """Seeds a, b, ... at two budgets: the second budget's values are the first's plus each seed's change."""
    runs = [chr(ord("a") + i) for i in range(len(changes_success))]
    first = {r: {"success": before[0] + 3.0 * i, "normalized_return": before[1] + 0.01 * i}
             for i, r in enumerate(runs)}
    second = {r: {"success": first[r]["success"] + ds, "normalized_return": first[r]["normalized_return"] + dr}
              for r, ds, dr in zip(runs, changes_success, changes_return)}
    return Series("monoped", 5, "substituted", "mc", {100000: first, 200000: second})


def test_settled_is_an_equivalence_test_with_four_states():
    """Settled only where the change's CI lies inside the margins; a CI that holds 0 but is wide is not yet known."""
    tight_flat = _series([-1.0, 0.5, 1.0, -0.5, 0.0], [0.005, -0.004, 0.0, 0.002, -0.003])
    noisy_flat = _series([-30.0, 25.0, 10.0, -20.0, 15.0], [-0.15, 0.12, 0.05, -0.10, 0.08])
    rising = _series([20.0, 30.0, 25.0, 35.0, 22.0], [0.10, 0.15, 0.12, 0.18, 0.11])
    falling = _series([-20.0, -30.0, -25.0, -35.0, -22.0], [-0.10, -0.15, -0.12, -0.18, -0.11])
    flags = {name: settled(s)[0] for name, s in
             [("tight flat", tight_flat), ("noisy flat", noisy_flat), ("rising", rising), ("falling", falling)]}
    assert flags == {"tight flat": "settled", "noisy flat": "not yet known", "rising": "rising", "falling": "falling"}
    # the noisy series' CI holds 0: the old rule called it settled; it is wider than the margins
    _, changes = settled(noisy_flat)
    assert changes["success"].low < 0 < changes["success"].high and changes["success"].high > 5.0
    # margins decide: the tight series is not settled within ±0.5 points, the noisy one is within ±40 and ±0.2
    assert settled(tight_flat, Margins(success=0.5))[0] == "not yet known"
    assert settled(noisy_flat, Margins(success=40.0, normalized_return=0.2))[0] == "settled"
    # one metric inside its margin, the other rising: rising; success rising and return falling: not yet known
    assert settled(_series([0.0] * 5, [0.10, 0.15, 0.12, 0.18, 0.11]))[0] == "rising"
    assert settled(_series([20.0, 30.0, 25.0, 35.0, 22.0], [-0.10, -0.15, -0.12, -0.18, -0.11]))[0] == "not yet known"
    with pytest.raises(ValueError, match="margin for success must be a positive number, got 0"):
        Margins(success=0)


def test_learner_comparison(report):
    root, _ = report
    rows = {int(r["frames"]): r for r in rows_of(root / "out" / LEARNERS_CSV)}
    assert set(rows) == set(BUDGETS)
    r = rows[300]
    assert (r["controller"], r["learner"], r["versus"]) == ("mc", "sac", "sb3_sac")
    assert float(r["success_learner"]) == pytest.approx(85.0) and float(r["success_versus"]) == pytest.approx(55.0)
    assert (r["success_learner_n"], r["success_versus_n"]) == ("3", "3")
    assert float(r["success_difference"]) == pytest.approx(30.0)         # sac - sb3_sac
    assert 0 < float(r["success_difference_ci_low"]) <= 30.0 <= float(r["success_difference_ci_high"])
    assert float(r["normalized_return_difference"]) == pytest.approx(0.2)
    low, high = float(r["normalized_return_difference_ci_low"]), float(r["normalized_return_difference_ci_high"])
    assert 0 < low <= 0.2 <= high
    assert float(r["stochastic_success_difference"]) == pytest.approx(15.0)  # the fixture's stochastic = half
    assert float(r["stochastic_normalized_return_difference"]) == pytest.approx(0.1)
    assert float(r["stochastic_success_difference_ci_low"]) <= 15.0 <= float(r["stochastic_success_difference_ci_high"])
    text = (root / "out" / "budgets_at.md").read_text()
    assert "## monoped: learners, SAC (sac) − SB3 (sb3_sac)" in text
    assert "| 3 Hz nominal | MC | 300 | 85.0 (3) | 55.0 (3) | +30.0 [" in text


def test_learners_per_seed(report):
    """Every seed's success and normalized return of both learners at each shared budget."""
    root, _ = report
    text = (root / "out" / "budgets_at.md").read_text()
    assert "## monoped: per seed, SAC and SB3" in text
    # seed 2 at 200: sac (0.8 + 0.1) x 100, sb3 (0.4 + 0.1) x 100; returns 0.8, 0.55
    assert "| 3 Hz nominal | MC | 200 | 2 | 90.0 | 50.0 | 0.800 | 0.550 |" in text
    assert "| 3 Hz nominal | MC | 100 | 0 | 20.0 | 10.0 | 0.300 | 0.200 |" in text
    assert sum(line.startswith("| 3 Hz nominal | MC | ") and line.count("|") == 9
               for line in text.split("## monoped: per seed")[1].splitlines()) == 3 * 3  # budgets x seeds


def test_page_states_its_definitions_and_links(report):
    root, _ = report
    out = root / "out"
    text = (out / "budgets_at.md").read_text()
    assert "**Settled** is an equivalence test at a cell x controller's largest budget B_k" in text
    assert "reads *settled* when the CI lies inside ±margin (success ±5 points, normalized return ±0.03" in text
    assert "*not yet known* when it holds 0 but is wider than the margin" in text
    assert "fewer than 2 paired seeds" in text
    assert "Unlike `budget.md` (the periodic evaluations during training in metrics.csv" in text
    assert "eval.final_episodes fresh terrains per budget (100 by default)" in text
    assert "| 3 Hz nominal | MC | 200 | 3 | 85.0 [" in text
    assert "| 3 Hz nominal | FI300 | 100 | 2 | 12.5 [" in text
    assert "| 3 Hz nominal | MC (SB3) | 300 | 3 | 55.0 [" in text
    readme = (out / "README.md").read_text()
    assert "## Full evaluations at budgets (`budgets_at.md`)" in readme
    assert "3 cell x controller series" in readme and "1 settled, 2 rising, 0 falling, 0 not yet known, 0 n/a" in readme
    assert "| `budgets_at.md`, `budgets_at.csv`" in readme
    png = (out / "budgets_at.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert (out / "budgets_at.pdf").is_file()


def test_unreadable_results_at_is_skipped_and_said(tmp_path):
    folder = write_run(tmp_path / "runs", "mc", 0)
    write_run(tmp_path / "runs", "mc", 1)
    (folder / "results_at" / "200.json").write_text("{not json")
    (folder / "results_at" / "100.json").write_text(json.dumps(result(999, 0.5, 0.5)))  # says another budget
    run = next(r for r in find_runs(tmp_path / "runs") if r.seed == 0)
    assert sorted(run.results_at) == [300] and len(run.results_at_errors) == 2
    assert "unreadable results_at/200.json" in run.results_at_errors[1]
    build_report([tmp_path / "runs"], tmp_path / "out")
    rows = {int(r["frames"]): r for r in rows_of(tmp_path / "out" / "budgets_at.csv")}
    assert (rows[100]["seeds"], rows[200]["seeds"], rows[300]["seeds"]) == ("1", "1", "2")
    assert "unreadable results_at/" in (tmp_path / "out" / "missing.md").read_text()


def test_runs_without_results_at_change_nothing(tmp_path):
    """A report of the same runs without results_at/ has no budgets_at files and every other file the same."""
    write_grid(tmp_path / "runs", at=False)
    build_report([tmp_path / "runs"], tmp_path / "plain")
    plain = {p.name for p in (tmp_path / "plain").iterdir()}
    assert not any(n.startswith("budgets_at") for n in plain)
    assert "budgets_at" not in (tmp_path / "plain" / "README.md").read_text()
    for run in find_runs(tmp_path / "runs"):
        add_results_at(run.path, run.controller, run.seed, None if run.algo == "sac" else run.algo)
    build_report([tmp_path / "runs"], tmp_path / "at")
    at = {p.name for p in (tmp_path / "at").iterdir()}
    assert at - plain == set(FILES) | {LEARNERS_CSV}
    for name in sorted(plain - {"README.md"}):
        if not name.endswith(".pdf"):  # a pdf holds its creation date
            assert (tmp_path / "plain" / name).read_bytes() == (tmp_path / "at" / name).read_bytes(), name
    before = (tmp_path / "plain" / "README.md").read_text().splitlines()
    after = (tmp_path / "at" / "README.md").read_text().splitlines()
    assert not [d for d in difflib.ndiff(before, after) if d.startswith("- ")]     # only lines added
    # results_at/ gone again: a report into the same folder removes the stale budgets_at files
    for run in find_runs(tmp_path / "runs"):
        shutil.rmtree(run.path / "results_at")
    build_report([tmp_path / "runs"], tmp_path / "at")
    assert {p.name for p in (tmp_path / "at").iterdir()} == plain


def test_interim_counts_unfinished_runs_at_the_budgets_they_passed(tmp_path):
    """A run without results.json (killed) with results_at/100.json and 200.json: not counted by default
    (its numbers at 300 are to come), counted at 100 and 200 with --interim, which every
    other file ignores and the page and README say at their top."""
    for seed in OFFSET:
        write_run(tmp_path / "runs", "mc", seed)
    OFFSET[3] = 0.3  # seed 3's levels: +0.3 on every value
    try:
        open_run = write_run(tmp_path / "runs", "mc", 3, budgets=(100, 200))
    finally:
        del OFFSET[3]
    (open_run / "results.json").unlink()
    build_report([tmp_path / "runs"], tmp_path / "final")
    build_report([tmp_path / "runs"], tmp_path / "interim", interim=True)
    final = {int(r["frames"]): r for r in rows_of(tmp_path / "final" / "budgets_at.csv")}
    interim = {int(r["frames"]): r for r in rows_of(tmp_path / "interim" / "budgets_at.csv")}
    assert [final[b]["seeds"] for b in BUDGETS] == ["3", "3", "3"]
    assert [interim[b]["seeds"] for b in BUDGETS] == ["4", "4", "3"]
    assert float(final[200]["success"]) == pytest.approx(85.0)                    # 80, 85, 90
    assert float(interim[200]["success"]) == pytest.approx((80 + 85 + 90 + 110) / 4)
    assert interim[300] == final[300]
    page = (tmp_path / "interim" / "budgets_at.md").read_text()
    assert "**Interim** (`runners.report --interim`): besides the finished runs, 1 unfinished run count" in page
    assert "Interim" not in (tmp_path / "final" / "budgets_at.md").read_text()
    assert "1 unfinished run count" in (tmp_path / "interim" / "README.md").read_text()
    for name in ("tables.md", "success_rate.csv", "statistics.csv", "budget.csv"):
        assert (tmp_path / "final" / name).read_bytes() == (tmp_path / "interim" / name).read_bytes(), name
