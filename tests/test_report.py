"""The sweep report (muscoord.report, runners.report) on fake run folders."""

import csv
import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from muscoord.report import Run, build_report, stats
from muscoord.report.collect import read_error, read_metrics
from muscoord.report.curves import seed_band, task_figure
from runners.report import main

EPISODES = {0: 100, 1: 300}   # unequal episode counts: the pooling must weight them


def write_run(root, task, obs, freq, ctrl, seed, returns=None, successes=None, error=None, last_frame=3000):
    """A run folder as muscoord.training writes it; finished when `returns` is given."""
    folder = root / task / obs / f"{freq}hz" / ctrl / f"seed{seed}"
    folder.mkdir(parents=True)
    cfg = {"task": {"name": task}, "controller": {"tag": ctrl}, "obs": {"name": obs}, "freq": freq,
           "seed": seed, "total_frames": 3000, "eval": {"interval": 1000}}
    OmegaConf.save(OmegaConf.create(cfg), folder / "config.yaml")
    with (folder / "metrics.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["frames", "wall_time_s", "eval_return", "eval_normalized_return"])
        for frames in range(500, last_frame + 1, 500):
            evaluated = frames % 1000 == 0
            writer.writerow([frames, frames / 100, "", 0.1 * frames / 1000 if evaluated else ""])
    if error:
        (folder / "train.log").write_text("2024-05-01 10:00:00,000 INFO resuming\n"
                                          f"2024-05-01 10:00:01,000 ERROR {error}\n")
    if returns is not None:
        bound = 40.0 * freq
        results = {"task": task, "controller": ctrl, "obs": obs, "freq": freq, "seed": seed,
                   "total_frames": 3000, "episodes": len(returns), "success_rate": float(np.mean(successes)),
                   "normalized_return_mean": float(np.mean(returns) / bound),
                   "normalized_return_std": float(np.std(returns) / bound),
                   "return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
                   "forward_speed_mean": 1.0, "episode_length_mean": 100.0, "upper_bound": bound,
                   "term_forward_mean": 3.0, "wall_time_s": 10.0}
        (folder / "results.json").write_text(json.dumps(results))
    return folder


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """Monoped {20, 5} Hz x {nominal, delayed} x {MC, MO, FI300} x seeds {0, 1} and a biped cell;
    monoped 5 Hz delayed FI300 seed 1 failed, 5 Hz delayed MO seed 1 has no folder."""
    root = tmp_path_factory.mktemp("sweep")
    rng = np.random.default_rng(0)
    episodes = {}   # cell -> (all returns / bound, all successes) of the finished seeds
    level = {"mc": 0.7, "mo": 0.5, "fi300": 0.3}
    for task, freqs, conds in (("monoped", (20, 5), ("nominal", "delayed")), ("biped", (10,), ("nominal",))):
        for freq in freqs:
            for obs in conds:
                for ctrl in level:
                    for seed in (0, 1):
                        if (task, freq, obs, seed) == ("monoped", 5, "delayed", 1) and ctrl == "mo":
                            continue
                        if (task, freq, obs, ctrl, seed) == ("monoped", 5, "delayed", "fi300", 1):
                            write_run(root, task, obs, freq, ctrl, seed, error="non-finite loss_qvalue at frame 1500",
                                      last_frame=1500)
                            continue
                        n = EPISODES[seed]
                        returns = 40.0 * freq * (level[ctrl] + 0.1 * seed + 0.05 * rng.standard_normal(n))
                        p = {0: 0.4, 1: 0.6}[seed] if ctrl == "mc" else level[ctrl] - 0.1
                        successes = np.arange(n) < round(p * n)
                        write_run(root, task, obs, freq, ctrl, seed, returns, successes)
                        r, s = episodes.get((task, freq, obs, ctrl), ([], []))
                        episodes[(task, freq, obs, ctrl)] = (r + list(returns / (40.0 * freq)), s + list(successes))
    (root / "monoped" / "wandb" / "files").mkdir(parents=True)  # a config.yaml that is no run
    (root / "monoped" / "wandb" / "files" / "config.yaml").write_text("task:\n  value: {name: monoped}\n")
    summary = build_report([root])
    return root, summary, episodes


def read_csv(path):
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_finds_every_run_and_summarizes(sweep):
    root, summary, _ = sweep
    assert summary.out == root / "report"
    assert (summary.runs, summary.finished, summary.failed, summary.unfinished) == (29, 28, 1, 0)
    assert summary.missing_cells == 1
    runs = read_csv(root / "report" / "runs.csv")
    assert len(runs) == 29
    failed = [r for r in runs if r["status"] == "failed"]
    assert [(r["controller"], r["seed"], r["last_frame"]) for r in failed] == [("fi300", "1", "1500")]
    for name in ("README.md", "tables.md", "statistics.md", "statistics.csv", "missing.md", "curves_biped.pdf"):
        assert (root / "report" / name).stat().st_size > 0


def test_tables_equal_the_pooled_episodes(sweep):
    root, _, episodes = sweep
    success = {(r["task"], int(r["freq"]), r["condition"]): r for r in read_csv(root / "report" / "success_rate.csv")}
    ret = {(r["task"], int(r["freq"]), r["condition"]): r for r in read_csv(root / "report" / "normalized_return.csv")}
    assert set(success) == {("monoped", f, o) for f in (20, 5) for o in ("nominal", "delayed")} | {("biped", 10, "nominal")}
    for (task, freq, obs, ctrl), (r, s) in episodes.items():
        c = ctrl.upper()
        assert float(success[(task, freq, obs)][c]) == pytest.approx(100 * np.mean(s), abs=1e-9)
        assert float(ret[(task, freq, obs)][f"{c}_mean"]) == pytest.approx(np.mean(r), abs=1e-12)
        assert float(ret[(task, freq, obs)][f"{c}_std"]) == pytest.approx(np.std(r), abs=1e-12)
    # MC: fractions 0.4 (100 episodes) and 0.6 (300 episodes) -> 55.0 %
    assert float(success[("monoped", 20, "nominal")]["MC"]) == pytest.approx(55.0)
    assert success[("monoped", 20, "nominal")]["FI900"] == ""   # no runs
    assert success[("monoped", 5, "delayed")]["FI300_seeds"] == "1"   # the failed seed is not pooled


def test_equal_episodes_give_the_plain_mean(tmp_path):
    for seed, p in ((0, 0.4), (1, 0.6)):
        write_run(tmp_path, "monoped", "nominal", 20, "mc", seed, np.full(100, 400.0), np.arange(100) < p * 100)
    build_report([tmp_path], tmp_path / "out")
    row = read_csv(tmp_path / "out" / "success_rate.csv")[0]
    assert float(row["MC"]) == 50.0
    assert "| 20 Hz nominal | **50.0** | – |" in (tmp_path / "out" / "tables.md").read_text()


def test_bold_marks_the_row_best(sweep):
    root, _, _ = sweep
    text = (root / "report" / "tables.md").read_text()
    monoped = text.split("## monoped: Success rate")[1].split("##")[0]
    for line in monoped.splitlines()[2:]:
        if line.startswith("| 20 Hz") or line.startswith("| 5 Hz"):
            cells = line.strip("|").split("|")[1:]
            assert cells[0].strip().startswith("**") and sum("**" in c for c in cells) == 1, line
    assert "## biped: Normalized return" in text
    latex = (root / "report" / "tables.tex").read_text()
    assert latex.count(r"\begin{tabular}") == latex.count(r"\end{tabular}") == 4
    assert r"\textbf{" in latex and r"$\pm$" in latex and "–" not in latex
    for line in latex.splitlines():
        if line.startswith("20 Hz nominal"):
            assert line.count("&") == 6 and line.endswith(r"\\")
            assert line.split("&")[1].strip().startswith(r"\textbf{")


def test_iqm_bootstrap_and_probability_of_improvement():
    assert stats.iqm(np.arange(1, 9)) == 4.5           # middle half of 1..8: 3, 4, 5, 6
    assert stats.iqm([0, 1, 2, 3, 100]) == 2.0         # floor(5/4) = 1 cut at each end
    assert stats.iqm([1.0, 3.0]) == 2.0                # n < 4: the plain mean
    assert stats.probability_of_improvement([5, 6, 7], [1, 2]) == 1.0
    assert stats.probability_of_improvement([1, 2], [5, 6, 7]) == 0.0
    assert stats.probability_of_improvement([1, 2], [1, 2]) == 0.5
    assert stats.poi_ci([([5, 6, 7], [1, 2])]) == (1.0, 1.0)
    low, high = stats.bootstrap_ci([np.arange(10.0)], reps=2000, seed=3)
    assert 0 <= low < 4.5 < high <= 9
    assert stats.bootstrap_ci([np.arange(10.0)], reps=2000, seed=3) == (low, high)   # deterministic


def test_statistics_files(sweep):
    root, _, _ = sweep
    rows = read_csv(root / "report" / "statistics.csv")
    poi = {(r["freq"], r["condition"], r["versus"]): r for r in rows if r["statistic"] == "poi_normalized_return"
           and r["task"] == "monoped"}
    assert float(poi[("20", "nominal", "fi300")]["value"]) == 1.0   # MC 0.7/0.8 vs FI300 0.3/0.4
    assert float(poi[("all", "all", "mo")]["value"]) == 1.0
    iqm = [r for r in rows if r["statistic"] == "iqm_normalized_return" and r["task"] == "monoped"
           and r["freq"] == "5" and r["condition"] == "delayed" and r["controller"] == "fi300"]
    assert iqm[0]["n"] == "1" and iqm[0]["ci_low"] == iqm[0]["ci_high"]
    assert "P(MC > FI300)" in (root / "report" / "statistics.md").read_text()


def test_missing_runs_are_listed(sweep):
    root, _, _ = sweep
    text = (root / "report" / "missing.md").read_text()
    assert "| monoped | 5 Hz | delayed | FI300 | 1 | failed | 1500 | 3000 | non-finite loss_qvalue at frame 1500 |" in text
    assert "| monoped | 5 Hz | delayed | MO | 1 |" in text
    readme = (root / "report" / "README.md").read_text()
    assert "no run folder: monoped 5 Hz delayed MO seed 1" in readme and "runs.csv" in readme


def test_curves_png_is_written(sweep):
    root, _, _ = sweep
    png = root / "report" / "curves_monoped.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_one_panel_curves_figure_keeps_its_title_and_legend_inside_and_apart(tmp_path):
    """One cell gives a narrow figure: its title is wrapped, not cut at the edges, and the
    legend sits between the title and the panel without covering either."""
    runs = [Run(tmp_path, "monoped", ctrl, "substituted", 5, s, 3000, curve=[(0, 0.1 * s), (3000, 0.5)])
            for ctrl in ("mc", "mc-sb3") for s in (0, 1)]
    fig = task_figure(runs)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box, title = fig.bbox, fig._suptitle.get_window_extent(renderer)
    legend = fig.legends[0].get_window_extent(renderer)
    panel = fig.axes[0].get_tightbbox(renderer)  # with its own title
    assert box.x0 <= title.x0 and title.x1 <= box.x1 and title.y1 <= box.y1
    assert "\n" in fig._suptitle.get_text()
    assert legend.y1 <= title.y0 and panel.y1 <= legend.y0
    assert legend.y0 - panel.y1 < 0.3 * fig.dpi  # no empty band above the panel


def test_seeds_with_different_eval_frames_are_interpolated(tmp_path):
    seed0 = Run(tmp_path, "monoped", "mc", "nominal", 5, 0, 3000, curve=[(0, 0.0), (2000, 1.0)])
    seed1 = Run(tmp_path, "monoped", "mc", "nominal", 5, 1, 3000, curve=[(1000, 1.0), (3000, 1.0)])
    frames, mean, low, high = seed_band([seed0, seed1])
    assert list(frames) == [0, 1000, 2000, 3000]       # never extrapolated past a seed's own range
    assert list(mean) == [0.0, 0.75, 1.0, 1.0]
    assert list(low) == [0.0, 0.5, 1.0, 1.0] and list(high) == [0.0, 1.0, 1.0, 1.0]


def test_runner_errors_and_output(tmp_path, capsys, sweep):
    with pytest.raises(SystemExit) as err:
        main([str(tmp_path / "nowhere")])
    assert err.value.code == 2 and "nowhere does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit) as err:
        main([str(sweep[0] / "biped"), str(tmp_path / "empty")])
    message = capsys.readouterr().err
    assert err.value.code == 2 and "empty holds no training run" in message
    main([str(sweep[0] / "biped"), "--out", str(tmp_path / "out")])
    printed = capsys.readouterr().out.splitlines()
    assert printed == [str(tmp_path / "out"),
                       "6 runs found: 6 finished, 0 failed, 0 unfinished, 0 crashed at start, 0 corrupt; "
                       "0 grid points without a run folder"]


@pytest.mark.parametrize("line", ["2024-05-01 10:00:01,000 ERROR non-finite loss_actor at frame 50; stopped.",
                                  "[2024-05-01 10:00:01,000][muscoord.training][ERROR] - non-finite loss_actor "
                                  "at frame 50; stopped."])
def test_error_line_of_either_log_format(tmp_path, line):
    log = tmp_path / "train.log"
    log.write_text("2024-05-01 10:00:00,000 INFO resuming\n" + line + "\n")
    assert read_error(log) == "non-finite loss_actor at frame 50; stopped."


def test_unstable_final_episodes_are_warned_about(tmp_path):
    from muscoord.report.collect import find_runs
    from muscoord.report.grid import warning_lines

    write_run(tmp_path, "monoped", "nominal", 5, "mc", 0, np.ones(10), np.ones(10, bool))
    folder = write_run(tmp_path, "monoped", "nominal", 5, "mc", 1, np.ones(10), np.ones(10, bool))
    assert warning_lines(find_runs(tmp_path)) == []
    results = json.loads((folder / "results.json").read_text())
    (folder / "results.json").write_text(json.dumps({**results, "unstable_episodes": 2}))
    lines = warning_lines(find_runs(tmp_path))
    assert len(lines) == 1 and "unstable" in lines[0] and "(2 of 10)" in lines[0] and "seed1" in lines[0]


def test_runs_that_crashed_at_start_are_listed(tmp_path, capsys):
    """Folders a run left before its config.yaml (.hydra/, train.log, checkpoint.pt) and a config.yaml
    without metrics rows are listed as crashed, never silently skipped, and are in no table."""
    write_run(tmp_path, "monoped", "nominal", 5, "mc", 0, np.ones(10), np.ones(10, bool))
    # .hydra/config.yaml (Hydra's copy, with interpolations) and train.log, no config.yaml
    hydra_only = tmp_path / "monoped" / "nominal" / "5hz" / "mc" / "seed1"
    (hydra_only / ".hydra").mkdir(parents=True)
    (hydra_only / ".hydra" / "config.yaml").write_text(
        "task: {name: monoped, density: 4500.0}\ncontroller: {name: mc, tag: mc}\nobs: {name: nominal}\n"
        "freq: 5\nseed: 1\ntotal_frames: 3000\nalgo: {c_nu: 0.5, gamma: '${discount:${algo.c_nu},${freq}}'}\n")
    (hydra_only / "train.log").write_text("2024-05-01 10:00:01,000 ERROR CUDA out of memory\n")
    # a checkpoint only: identity unknown
    (tmp_path / "monoped" / "nominal" / "5hz" / "mc" / "seed2").mkdir()
    (tmp_path / "monoped" / "nominal" / "5hz" / "mc" / "seed2" / "checkpoint.pt").write_bytes(b"x")
    # config.yaml but no metrics.csv
    no_rows = write_run(tmp_path, "monoped", "nominal", 5, "mc", 3, last_frame=0)
    (no_rows / "metrics.csv").unlink()
    main([str(tmp_path), "--out", str(tmp_path / "out")])
    printed = capsys.readouterr().out.splitlines()[1]
    assert printed.startswith("4 runs found: 1 finished, 0 failed, 0 unfinished, 3 crashed at start, 0 corrupt")
    runs = {r["seed"]: r for r in read_csv(tmp_path / "out" / "runs.csv")}
    assert set(runs) == {"0", "1", "3"} and runs["1"]["status"] == runs["3"]["status"] == "crashed"
    assert "no config.yaml (found .hydra/, train.log)" in runs["1"]["problem"]
    assert "CUDA out of memory" in runs["1"]["problem"]
    assert "config.yaml but no metrics.csv rows" in runs["3"]["problem"]
    missing = (tmp_path / "out" / "missing.md").read_text()
    assert "| monoped | 5 Hz | nominal | MC | 1 | crashed |" in missing
    assert f"`{tmp_path / 'monoped' / 'nominal' / '5hz' / 'mc' / 'seed2'}`: crashed at start: no config.yaml " \
           "(found checkpoint.pt)" in missing
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "- crashed: monoped 5 Hz nominal MC seed 1" in readme and "seed2`: crashed at start" in readme
    assert read_csv(tmp_path / "out" / "success_rate.csv")[0]["MC_seeds"] == "1"


def test_a_run_whose_frames_repeat_or_go_back_is_flagged_not_finished(tmp_path, capsys):
    """Two processes appending to one metrics.csv: frames repeat and go back. Such a run is named
    with the reason and left out of the tables and curves even with results.json; a torn last
    line (a kill mid-write) is no disorder."""
    for seed in (0, 1, 2):
        write_run(tmp_path, "monoped", "nominal", 5, "mc", seed, np.full(10, 100.0 * (seed + 1)), np.ones(10, bool))
    seed1 = tmp_path / "monoped" / "nominal" / "5hz" / "mc" / "seed1" / "metrics.csv"
    with seed1.open("a") as f:
        f.write("1500,15.0,,\n2000,20.0,,\n")          # a second process's rows
    seed2 = tmp_path / "monoped" / "nominal" / "5hz" / "mc" / "seed2" / "metrics.csv"
    with seed2.open("a") as f:
        f.write("15")                                    # torn: no line end
    main([str(tmp_path), "--out", str(tmp_path / "out")])
    printed = capsys.readouterr().out.splitlines()[1]
    assert printed.startswith("3 runs found: 2 finished, 0 failed, 0 unfinished, 0 crashed at start, 1 corrupt")
    runs = {r["seed"]: r for r in read_csv(tmp_path / "out" / "runs.csv")}
    assert runs["1"]["status"] == "corrupt" and runs["0"]["status"] == runs["2"]["status"] == "finished"
    assert "frames repeat or go back in 1 row(s), first at line 8: frame 1500 goes back after 3000" in runs["1"]["problem"]
    assert "| monoped | 5 Hz | nominal | MC | 1 | corrupt |" in (tmp_path / "out" / "missing.md").read_text()
    ret = read_csv(tmp_path / "out" / "normalized_return.csv")[0]
    assert ret["MC_seeds"] == "2" and float(ret["MC_mean"]) == pytest.approx((100 + 300) / 2 / 200)
    last, _, _, disorder = read_metrics(seed2)
    assert last == 3000 and disorder is None
    with seed2.open("a") as f:
        f.write("00,15.0,,\n1500,15.0,,\n")          # the torn row completed, then repeated
    assert "in 2 row(s), first at line 8: frame 1500 goes back after 3000" in read_metrics(seed2).disorder
    seed2.write_text("frames,wall_time_s\n500,1\n1000,2\n1000,2\n")
    assert "in 1 row(s), first at line 4: frame 1000 repeats after 1000" in read_metrics(seed2).disorder


def test_a_sweep_whose_only_run_is_corrupt_still_reports(tmp_path, capsys):
    """Every run of a task corrupt: no curve to draw, and the report says so instead of a
    matplotlib trace (tests/fault_probes.py found this)."""
    write_run(tmp_path, "monoped", "nominal", 5, "mc", 0, np.ones(10), np.ones(10, bool))
    with (tmp_path / "monoped" / "nominal" / "5hz" / "mc" / "seed0" / "metrics.csv").open("a") as f:
        f.write("1500,15.0,,\n")
    main([str(tmp_path), "--out", str(tmp_path / "out")])
    printed = capsys.readouterr().out.splitlines()[1]
    assert printed.startswith("1 runs found: 0 finished, 0 failed, 0 unfinished, 0 crashed at start, 1 corrupt")
    assert not list((tmp_path / "out").glob("curves_*"))


def test_a_packs_own_folder_is_no_run(tmp_path, capsys):
    """A pack's .../seeds0-1 folder (Hydra's record and pack.log, muscoord.pack) is neither a run
    nor a run that crashed at start: its members are the seed<s> folders beside it."""
    for seed in (0, 1):
        write_run(tmp_path, "monoped", "nominal", 5, "mc", seed, np.ones(10), np.ones(10, bool))
    record = tmp_path / "monoped" / "nominal" / "5hz" / "mc" / "seeds0-1"
    (record / ".hydra").mkdir(parents=True)
    (record / ".hydra" / "config.yaml").write_text("seeds: [0, 1]\n")
    (record / "pack.log").write_text("2026-12-15 10:00:00,000 INFO training in a pack of seeds [0, 1]\n")
    main([str(tmp_path), "--out", str(tmp_path / "out")])
    printed = capsys.readouterr().out.splitlines()[1]
    assert printed.startswith("2 runs found: 2 finished, 0 failed, 0 unfinished, 0 crashed at start, 0 corrupt")
