"""Issue 14: the learner (algo.name) as a grid axis: its own run folders, experiment=learner_check,
and a report that keeps TorchRL's SAC and stable-baselines3's SAC apart."""

import csv
import json

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from muscoord.config import CONF_DIR
from muscoord.report import build_report, find_runs, grid
from muscoord.report.scores import load


def write_run(root, ctrl, seed, algo=None, level=0.5, freq=3, obs="nominal", n=20):
    """A finished run folder as muscoord.learners.packed / muscoord.learners.sb3 write it; algo None: a config
    without algo.name, as conf/algo/sac.yaml leaves it."""
    suffix = "" if algo in (None, "sac") else "-sb3"
    folder = root / "monoped" / obs / f"{freq}hz" / f"{ctrl}{suffix}" / f"seed{seed}"
    folder.mkdir(parents=True)
    cfg = {"task": {"name": "monoped"}, "controller": {"tag": ctrl}, "obs": {"name": obs}, "freq": freq,
           "seed": seed, "total_frames": 3000, "algo": {"lr": 3e-4} if algo is None else {"name": algo}}
    OmegaConf.save(OmegaConf.create(cfg), folder / "config.yaml")
    with (folder / "metrics.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["frames", "eval_normalized_return", "eval_success_rate"])
        for frames in (1000, 2000, 3000):
            writer.writerow([frames, level * frames / 3000, 0.5])
    bound = 40.0 * freq
    returns = bound * (level + 0.01 * seed + 0.01 * np.arange(n) / n)
    results = {"episodes": n, "success_rate": level, "normalized_return_mean": float(np.mean(returns) / bound),
               "normalized_return_std": float(np.std(returns) / bound), "return_mean": float(np.mean(returns)),
               "return_std": float(np.std(returns)), "forward_speed_mean": 1.0, "episode_length_mean": 60.0,
               "upper_bound": bound, "wall_time_s": 1.0}
    if algo is not None:
        results["algo"] = algo
    (folder / "results.json").write_text(json.dumps(results))
    return folder


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """MC and FI300 x seeds 0-2 of each learner: TorchRL's SAC (MC 0.7, FI300 0.3), SB3's (MC 0.6, FI300 0.4)."""
    root = tmp_path_factory.mktemp("mixed")
    for algo, levels in ((None, {"mc": 0.7, "fi300": 0.3}), ("sb3_sac", {"mc": 0.6, "fi300": 0.4})):
        for ctrl, level in levels.items():
            for seed in range(3):
                write_run(root, ctrl, seed, algo, level)
    return root, build_report([root])


def test_runs_know_their_learner(mixed):
    root, _ = mixed
    runs = find_runs(root)
    assert sorted({(r.controller, r.algo) for r in runs}) == [("fi300", "sac"), ("fi300", "sb3_sac"),
                                                              ("mc", "sac"), ("mc", "sb3_sac")]
    assert grid.label(grid.learner_key("mc", "sb3_sac")) == "MC (SB3)" and grid.label("mc") == "MC"


def test_tables_and_csv_have_a_column_per_learner(mixed):
    root, summary = mixed
    out = summary.out
    assert summary.finished == 12 and summary.missing_cells == 0
    tables = (out / "tables.md").read_text()
    head = next(line for line in tables.splitlines() if line.startswith("| | MC"))
    assert head.split(" | ")[1:4] == ["MC", "MO", "FI200"] and "MC (SB3)" in head and "FI300 (SB3)" in head
    row = next(line for line in tables.splitlines() if line.startswith("| 3 Hz nominal | **70.0**"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    labels = [c.strip() for c in head.strip("|").split("|")]
    assert cells[labels.index("FI300")] == "30.0" and cells[labels.index("MC (SB3)")] == "60.0"
    assert cells[labels.index("FI300 (SB3)")] == "40.0"
    with (out / "success_rate.csv").open() as f:
        (line,) = list(csv.DictReader(f))
    assert float(line["MC"]) == pytest.approx(70) and float(line["MC (SB3)"]) == pytest.approx(60)
    assert line["MC_seeds"] == "3" and line["FI300 (SB3)_seeds"] == "3"
    assert "\\textbf{70.0}" in (out / "tables.tex").read_text() and "MC (SB3)" in (out / "tables.tex").read_text()
    with (out / "runs.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {(r["controller"], r["algo"]) for r in rows} == {("mc", "sac"), ("fi300", "sac"), ("mc", "sb3_sac"),
                                                            ("fi300", "sb3_sac")}
    readme = (out / "README.md").read_text()
    assert "## Learners" in readme and "`sb3_sac` (6 runs" in readme
    # one seed of each learner is not a duplicate of the other's
    assert "run folders for" not in (out / "missing.md").read_text()


def test_scores_and_marl_eval_keep_the_learners_apart(mixed):
    _, summary = mixed
    s = load(summary.out / "scores.npz")
    assert s.controllers == ["mc", "fi300", "mc@sb3_sac", "fi300@sb3_sac"]
    assert s.cell_names == ["monoped/3hz/nominal"] and s.seeds == [0, 1, 2]
    np.testing.assert_allclose(s.scores["success_rate"]["mc@sb3_sac"][:, 0], [0.6] * 3)
    np.testing.assert_allclose(s.scores["success_rate"]["mc"][:, 0], [0.7] * 3)
    assert set(s.complete("normalized_return")) == set(s.controllers)
    marl = json.loads((summary.out / "marl_eval.json").read_text())
    assert sorted(marl["monoped"]["3hz_nominal"]) == ["fi300", "fi300@sb3_sac", "mc", "mc@sb3_sac"]
    with (summary.out / "aggregates.csv").open() as f:
        assert {r["controller"] for r in csv.DictReader(f)} == set(s.controllers)
    for name in ("aggregates_monoped.png", "profiles_monoped.png", "curves_monoped.png", "budget.md"):
        assert (summary.out / name).is_file(), name
    assert "FI300 (SB3)" in (summary.out / "budget.md").read_text()


def test_statistics_compare_mc_within_each_learner(mixed):
    _, summary = mixed
    with (summary.out / "statistics.csv").open() as f:
        poi = [r for r in csv.DictReader(f) if r["statistic"] == "poi_normalized_return" and r["freq"] != "all"]
    assert {(r["controller"], r["versus"]) for r in poi} == {("mc", "fi300"), ("mc@sb3_sac", "fi300@sb3_sac")}
    assert all(float(r["value"]) == 1.0 for r in poi)
    text = (summary.out / "statistics.md").read_text()
    assert "P(MC > FI300)" in text and "P(MC (SB3) > FI300 (SB3))" in text
    assert "| 3 Hz nominal | MC (SB3) | 3 |" in text


def test_one_learner_has_no_learner_marks(tmp_path):
    """Runs of TorchRL's SAC alone (with or without algo.name): bare controller names, no algo column."""
    write_run(tmp_path, "mc", 0, None, 0.7)
    write_run(tmp_path, "fi300", 0, "sac", 0.3)
    summary = build_report([tmp_path])
    assert "(SAC)" not in (summary.out / "tables.md").read_text() and "@" not in (summary.out / "tables.md").read_text()
    assert "## Learners" not in (summary.out / "README.md").read_text()
    with (summary.out / "runs.csv").open() as f:
        assert "algo" not in next(csv.reader(f))
    assert load(summary.out / "scores.npz").controllers == ["mc", "fi300"]


def hydra_cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides), return_hydra_config=True)


def test_the_learners_run_folders_differ():
    sac, sb3 = (hydra_cfg(f"algo={a}", "freq=3", "seed=2") for a in ("sac", "sb3_sac"))
    # TorchRL's paths are what they were before the learner axis
    assert sac.hydra.run.dir == "outputs/runs/monoped/nominal/3hz/mc/seed2"
    assert sac.hydra.sweep.subdir == "monoped/nominal/3hz/mc/seed2"
    assert (sac.run_name, sac.run_group) == ("monoped-nominal-3hz-mc-s2", "monoped-nominal-3hz-mc")
    assert sb3.hydra.run.dir == "outputs/runs/monoped/nominal/3hz/mc-sb3/seed2"
    assert sb3.hydra.sweep.subdir == "monoped/nominal/3hz/mc-sb3/seed2"
    assert (sb3.run_name, sb3.run_group) == ("monoped-nominal-3hz-mc-sb3-s2", "monoped-nominal-3hz-mc-sb3")


def test_learner_check_lists_30_solo_runs_in_30_folders():
    """MC and FI300 at 3 Hz nominal, and MC at 5 Hz substituted (issue 19), x 5 seeds x both learners."""
    from muscoord.grid import grid_jobs, grid_runs

    jobs = grid_jobs("learner_check")
    runs = grid_runs("learner_check", jobs)
    assert len(jobs) == len(runs) == 30 and all(r.pack is None for r in runs)
    assert not any(o.startswith("seeds=") for job in jobs for o in job)
    folders = {str(r.folder) for r in runs}
    assert len(folders) == 30
    assert "outputs/learner_check/monoped/nominal/3hz/mc/seed0" in folders
    assert "outputs/learner_check/monoped/nominal/3hz/fi300-sb3/seed4" in folders
    assert "outputs/learner_check/monoped/substituted/5hz/mc-sb3/seed4" in folders
    assert "outputs/learner_check/monoped/substituted/5hz/fi300/seed0" not in folders
    assert sorted({o for job in jobs for o in job if o.split("=")[0] in ("algo", "cell")}) == [
        "algo=sac", "algo=sb3_sac", "cell=fi300_3hz_nominal", "cell=mc_3hz_nominal", "cell=mc_5hz_substituted"]


SMALL = ["logger=none", "progress=false", "freq=3", "algo.num_threads=1", "algo.hidden=[32,32]", "algo.batch_size=32",
         "algo.warmup_frames=100", "eval.interval=500", "eval.episodes=2", "eval.final_episodes=3",
         "checkpoint.interval=500"]


def test_report_of_an_sb3_run_beside_a_torchrl_run(tmp_path, capsys):
    """Issue 14 acceptance 2: a 1500-frame algo=sb3_sac run leaves the run folder, and the report of it
    beside a TorchRL run of the same cell shows both learners, in the tables and in scores.npz."""
    pytest.importorskip("gymnasium")
    pytest.importorskip("stable_baselines3")
    import torch
    from omegaconf import open_dict

    from muscoord import train
    from runners.report import main

    threads = torch.get_num_threads()
    folders = []
    try:
        for algo, frames in (("sb3_sac", 1500), ("sac", 300)):
            cfg = hydra_cfg(f"algo={algo}", f"total_frames={frames}", *SMALL)
            folder = tmp_path / str(cfg.hydra.sweep.subdir)  # where a sweep puts it
            with open_dict(cfg):
                del cfg["hydra"]
            train.run_one(cfg, folder)
            folders.append(folder)
    finally:
        torch.set_num_threads(threads)
    sb3_dir, sac_dir = folders
    assert sb3_dir.parent.name == "mc-sb3" and sac_dir.parent.name == "mc" and sb3_dir.parent.parent == sac_dir.parent.parent
    for name in ("config.yaml", "metrics.csv", "checkpoint.pt", "results.json", "episodes.csv"):
        assert (sb3_dir / name).is_file(), name
    assert json.loads((sb3_dir / "results.json").read_text())["total_frames"] == 1500
    summary = main([str(tmp_path)])
    assert summary.finished == 2 and summary.missing_cells == 0
    tables = (summary.out / "tables.md").read_text()
    head = next(line for line in tables.splitlines() if line.startswith("| | MC"))
    assert "| MC |" in head and "| MC (SB3) |" in head
    row = next(line for line in tables.splitlines() if line.startswith("| 3 Hz nominal"))
    labels = [c.strip() for c in head.strip("|").split("|")]
    cells = [c.strip().strip("*") for c in row.strip("|").split("|")]
    assert cells[labels.index("MC")] != "–" and cells[labels.index("MC (SB3)")] != "–"
    s = load(summary.out / "scores.npz")
    assert s.controllers == ["mc", "mc@sb3_sac"]
    for key, folder in (("mc", sac_dir), ("mc@sb3_sac", sb3_dir)):
        results = json.loads((folder / "results.json").read_text())
        assert s.scores["normalized_return"][key][0, 0] == pytest.approx(results["normalized_return_mean"])


@pytest.mark.parametrize("saved, now", [("sb3_sac", "sac"), ("sac", "sb3_sac")])
def test_cli_refuses_a_folder_of_the_other_learner_in_one_line(tmp_path, saved, now):
    """runners.train on a run folder of the other learner: a one-line error naming algo.name, no trace."""
    import subprocess
    import sys

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[f"algo={saved}", "logger=none"])
    folder = tmp_path / "run"
    folder.mkdir()
    OmegaConf.save(cfg, folder / "config.yaml", resolve=True)  # what a run of `saved` leaves first
    before = sorted(p.name for p in folder.iterdir())
    done = subprocess.run([sys.executable, "-m", "runners.train", f"algo={now}", "logger=none", "progress=false",
                           "algo.num_threads=1", f"hydra.run.dir={folder}"], capture_output=True, text=True,
                          cwd=CONF_DIR.parent, timeout=300)
    lines = done.stderr.strip().splitlines()
    assert done.returncode != 0 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith("error: ") and "refusing to resume" in lines[0]
    expected = {"sb3_sac": "'sb3_sac' -> None", "sac": "None -> 'sb3_sac'"}[saved]
    assert f"algo.name: {expected}" in lines[0]
    assert sorted(p.name for p in folder.iterdir()) == before  # nothing written
