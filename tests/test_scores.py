"""Scores others can analyse (episodes.csv, scores.npz, marl_eval.json) and the report's
statistics held to rliable itself (issue 14, items 3 and 4)."""

import csv
import json
import os

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from muscoord.evaluation import EPISODE_COLUMNS, episode_table, evaluate, read_episodes, write_episodes
from muscoord.make import build_env, env_config
from muscoord.report import aggregates, build_report, stats
from muscoord.report.scores import load

PNG, PDF = b"\x89PNG\r\n\x1a\n", b"%PDF"


def rliable():
    """(library, metrics) of rliable; CI installs it (the dev extra), so there its absence fails."""
    if not os.environ.get("CI"):
        pytest.importorskip("rliable", reason='needs pip install "muscoord[stats]"')
    from rliable import library, metrics
    return library, metrics


@pytest.fixture
def legacy_seed():
    """rliable resamples with np.random's global state: seed it, and put it back afterwards."""
    state = np.random.get_state()
    np.random.seed(0)
    yield
    np.random.set_state(state)


# ---------------------------------------------------------------- per-episode scores
def test_evaluate_returns_each_episode_and_episodes_csv_holds_them(tmp_path):
    env = build_env(env_config("monoped", "mc", "nominal", 20), num_envs=2, seed=0)
    result = evaluate(lambda td: td.set("action", torch.zeros(2, 8)), env, episodes=3)  # 2 batches, 1 of 2 kept
    for key in ("returns", "successes", "speeds", "lengths", "unstable"):
        assert len(result[key]) == 3, key
    assert np.mean(result["speeds"]) == pytest.approx(result["forward_speed_mean"])
    assert np.mean(result["lengths"]) == pytest.approx(result["episode_length_mean"])
    assert sum(result["unstable"]) == result["unstable_episodes"]
    assert all(0 < n <= env.base_env.max_steps for n in result["lengths"])
    noisy = {**result, "returns": [r + 1.0 for r in result["returns"]]}
    path = tmp_path / "episodes.csv"
    write_episodes(result, path, stochastic=noisy)
    assert [p.name for p in tmp_path.iterdir()] == ["episodes.csv"]          # no temp file left
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == EPISODE_COLUMNS and len(rows) == 6
    assert [r["policy"] for r in rows] == ["deterministic"] * 3 + ["stochastic"] * 3
    back = read_episodes(path)
    det = back["deterministic"]
    np.testing.assert_allclose(det["return"], result["returns"])
    np.testing.assert_allclose(det["normalized_return"], np.array(result["returns"]) / result["upper_bound"])
    assert det["normalized_return"].mean() == pytest.approx(result["normalized_return_mean"])
    assert det["success"].mean() == pytest.approx(result["success_rate"])
    np.testing.assert_allclose(det["forward_speed"], result["speeds"])
    assert list(det["length"]) == result["lengths"]
    np.testing.assert_allclose(back["stochastic"]["return"], det["return"] + 1.0)


def test_a_training_run_leaves_episodes_csv_beside_results_json(tmp_path):
    from hydra import compose, initialize_config_dir

    from muscoord import train
    from muscoord.config import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["logger=none", "progress=false", "freq=20", "total_frames=100",
                                           "algo.hidden=[16,16]", "algo.batch_size=16", "algo.warmup_frames=50",
                                           "frames_per_batch=50", "eval.episodes=1", "eval.final_episodes=3"])
    results = train.run_one(cfg, tmp_path / "run")
    table = read_episodes(tmp_path / "run" / "episodes.csv")
    assert set(table) == {"deterministic", "stochastic"}   # eval.final_stochastic is on by default
    det = table["deterministic"]
    assert len(det["return"]) == results["episodes"] == 3
    assert det["normalized_return"].mean() == pytest.approx(results["normalized_return_mean"])
    assert det["success"].mean() == pytest.approx(results["success_rate"])
    assert det["forward_speed"].mean() == pytest.approx(results["forward_speed_mean"])
    assert det["length"].mean() == pytest.approx(results["episode_length_mean"])
    assert table["stochastic"]["success"].mean() == pytest.approx(results["stochastic_success_rate"])
    assert table["stochastic"]["normalized_return"].mean() == pytest.approx(results["stochastic_normalized_return_mean"])


def test_episode_table_refuses_a_summary_without_per_episode_lists():
    with pytest.raises(ValueError, match="not a result of muscoord.evaluation.evaluate: no returns"):
        episode_table({"success_rate": 1.0, "upper_bound": 400.0, "successes": [], "speeds": [], "lengths": [],
                       "unstable": []})
    with pytest.raises(ValueError, match="policy must be one of"):
        episode_table({}, policy="greedy")


# ---------------------------------------------------------------- a synthetic sweep
CELLS = [("monoped", 20, "nominal"), ("monoped", 20, "delayed"), ("monoped", 5, "nominal"),
         ("monoped", 5, "delayed"), ("biped", 10, "nominal")]
LEVEL = {"mc": 0.6, "fi300": 0.3}
EPISODES = 8


def make_result(rng, bound, level):
    """An `evaluate`-like result of EPISODES episodes around `level` (normalized)."""
    returns = list(bound * np.clip(level + 0.2 * rng.standard_normal(EPISODES), 0, 1))
    successes = [bool(s) for s in rng.uniform(size=EPISODES) < level]
    speeds, lengths = list(rng.uniform(0, 1.5, EPISODES)), [int(n) for n in rng.integers(10, 400, EPISODES)]
    return {"episodes": EPISODES, "success_rate": float(np.mean(successes)),
            "normalized_return_mean": float(np.mean(returns) / bound),
            "normalized_return_std": float(np.std(returns) / bound), "return_mean": float(np.mean(returns)),
            "return_std": float(np.std(returns)), "forward_speed_mean": float(np.mean(speeds)),
            "episode_length_mean": float(np.mean(lengths)), "unstable_episodes": 0, "upper_bound": bound,
            "returns": returns, "successes": successes, "speeds": speeds, "lengths": lengths,
            "unstable": [False] * EPISODES}


def write_run(root, rng, task, freq, obs, ctrl, seed, episodes_file=True):
    """A finished run folder as muscoord.train leaves it: config.yaml, metrics.csv with two
    evaluations, results.json (with the stochastic evaluation's keys), episodes.csv."""
    folder = root / task / obs / f"{freq}hz" / ctrl / f"seed{seed}"
    folder.mkdir(parents=True)
    cfg = {"task": {"name": task}, "controller": {"tag": ctrl}, "obs": {"name": obs}, "freq": freq,
           "seed": seed, "total_frames": 2000}
    OmegaConf.save(OmegaConf.create(cfg), folder / "config.yaml")
    with (folder / "metrics.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["frames", "eval_normalized_return", "eval_success_rate", "eval_forward_speed"])
        writer.writerows([[500, "", "", ""], [1000, 0.1, 0.0, 0.2], [2000, 0.3, 0.5, 0.4]])
    final = make_result(rng, 40.0 * freq, LEVEL[ctrl] + 0.05 * seed)
    noisy = make_result(rng, 40.0 * freq, LEVEL[ctrl] - 0.1)
    results = {k: v for k, v in final.items() if not isinstance(v, list)}
    for key in ("success_rate", "normalized_return_mean", "forward_speed_mean"):
        results[f"stochastic_{key}"] = noisy[key]
    (folder / "results.json").write_text(json.dumps(results))
    if episodes_file:
        write_episodes(final, folder / "episodes.csv", stochastic=noisy)
    return results, final


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """Monoped 4 cells x {MC, FI300} x seeds {0, 1, 2} and biped 10 Hz nominal MC only;
    monoped 5 Hz delayed FI300 seed 2 has no folder; monoped 20 Hz nominal MC seed 1 no episodes.csv."""
    root = tmp_path_factory.mktemp("sweep")
    rng = np.random.default_rng(0)
    results = {}
    for cell in CELLS:
        for ctrl in LEVEL:
            for seed in (0, 1, 2):
                if (cell, ctrl, seed) == (CELLS[3], "fi300", 2) or (cell[0] == "biped" and ctrl == "fi300"):
                    continue
                results[cell + (ctrl, seed)] = write_run(root, rng, *cell, ctrl, seed,
                                                         episodes_file=(cell, ctrl, seed) != (CELLS[0], "mc", 1))
    build_report([root])
    return root / "report", results


def test_scores_npz_holds_every_final_score_in_rliable_shape(sweep):
    out, results = sweep
    s = load(out / "scores.npz")
    assert s.cell_names == ["monoped/20hz/nominal", "monoped/20hz/delayed", "monoped/5hz/nominal",
                            "monoped/5hz/delayed", "biped/10hz/nominal"]
    assert s.cells == CELLS and s.seeds == [0, 1, 2] and s.controllers == ["mc", "fi300"]
    assert list(s.scores) == ["success_rate", "normalized_return", "return", "forward_speed", "episode_length",
                              "stochastic_success_rate", "stochastic_normalized_return",
                              "stochastic_forward_speed"]
    keys = {"success_rate": "success_rate", "normalized_return": "normalized_return_mean",
            "stochastic_normalized_return": "stochastic_normalized_return_mean"}
    for metric, key in keys.items():
        for ctrl in LEVEL:
            x = s.scores[metric][ctrl]
            assert x.shape == (3, 5)
            for j, cell in enumerate(CELLS):
                for i, seed in enumerate((0, 1, 2)):
                    got = results.get(cell + (ctrl, seed))
                    if got is None:
                        assert np.isnan(x[i, j]), (metric, ctrl, cell, seed)
                    else:
                        assert x[i, j] == got[0][key], (metric, ctrl, cell, seed)
    assert np.isnan(s.scores["normalized_return"]["fi300"][:, 4]).all()         # no biped FI300
    assert np.isnan(s.scores["normalized_return"]["fi300"][2, 3])               # its missing seed
    with np.load(out / "scores.npz") as z:                                      # plain numpy, no pickle
        assert z["normalized_return/mc"].shape == (3, 5) and list(z["cells"])[0] == "monoped/20hz/nominal"
    full = s.complete("normalized_return")                                      # for rliable: no NaN
    assert full["mc"].shape == (3, 4) and full["fi300"].shape == (2, 4)         # biped column dropped
    np.testing.assert_array_equal(full["fi300"], s.scores["normalized_return"]["fi300"][:2, :4])
    with pytest.raises(KeyError, match="no metric 'auc'"):
        s.complete("auc")


def test_marl_eval_json_follows_the_raw_data_format(sweep):
    out, results = sweep
    data = json.loads((out / "marl_eval.json").read_text())
    assert list(data) == ["monoped", "biped"]
    assert list(data["monoped"]) == ["20hz_nominal", "20hz_delayed", "5hz_nominal", "5hz_delayed"]
    assert list(data["biped"]["10hz_nominal"]) == ["mc"]
    assert list(data["monoped"]["5hz_delayed"]["fi300"]) == ["seed_0", "seed_1"]
    run = data["monoped"]["20hz_delayed"]["mc"]["seed_2"]
    assert run["step_0"] == {"step_count": 1000, "normalized_return": [0.1], "success_rate": [0.0],
                             "forward_speed": [0.2]}
    assert run["step_1"]["step_count"] == 2000 and set(run) == {"step_0", "step_1", "absolute_metrics"}
    final = results[("monoped", 20, "delayed", "mc", 2)][1]
    absolute = run["absolute_metrics"]
    assert absolute["normalized_return"] == pytest.approx(list(np.array(final["returns"]) / final["upper_bound"]))
    assert absolute["success_rate"] == [float(x) for x in final["successes"]]
    assert absolute["return"] == pytest.approx(final["returns"])
    assert absolute["episode_length"] == final["lengths"]
    # a run without episodes.csv: the one mean of results.json
    bare = data["monoped"]["20hz_nominal"]["mc"]["seed_1"]["absolute_metrics"]
    assert bare["normalized_return"] == [results[("monoped", 20, "nominal", "mc", 1)][0]["normalized_return_mean"]]


def test_aggregates_csv_and_rliable_figures(sweep):
    out, results = sweep
    with (out / "aggregates.csv").open(newline="") as f:
        rows = {(r["task"], r["metric"], r["aggregate"], r["controller"]): r for r in csv.DictReader(f)}
    # independently: the 4 monoped cells' scores of each controller
    for ctrl, seeds in (("mc", (0, 1, 2)), ("fi300", (0, 1, 2))):
        per_cell = [[results[c + (ctrl, s)][0]["normalized_return_mean"] for s in seeds if c + (ctrl, s) in results]
                    for c in CELLS[:4]]
        flat = np.concatenate(per_cell)
        expected = {"median": np.median([np.mean(x) for x in per_cell]),
                    "mean": np.mean([np.mean(x) for x in per_cell]),
                    "iqm": np.mean(np.sort(flat)[len(flat) // 4: len(flat) - len(flat) // 4]),
                    "optimality_gap": 1.0 - np.mean(np.minimum(flat, 1.0))}
        for name, value in expected.items():
            row = rows[("monoped", "normalized_return", name, ctrl)]
            assert float(row["value"]) == pytest.approx(value, abs=1e-12), (ctrl, name)
            assert float(row["ci_low"]) <= float(row["value"]) <= float(row["ci_high"])
            assert (int(row["runs"]), int(row["cells"])) == (len(flat), 4)
    assert rows[("monoped", "normalized_return", "iqm", "fi300")]["runs"] == "11"   # a missing seed
    assert ("biped", "success_rate", "mean", "mc") in rows and ("biped", "success_rate", "mean", "fi300") not in rows
    for name in ("aggregates_monoped", "profiles_monoped", "aggregates_biped", "profiles_biped"):
        assert (out / f"{name}.png").read_bytes()[:8] == PNG and (out / f"{name}.png").stat().st_size > 10_000
        assert (out / f"{name}.pdf").read_bytes()[:4] == PDF and (out / f"{name}.pdf").stat().st_size > 5_000
    readme = (out / "README.md").read_text()
    assert "scores.npz" in readme and "marl_eval.json" in readme and "profiles_<task>.png" in readme


def test_ragged_cells_need_a_score_each():
    with pytest.raises(ValueError, match="every cell needs at least one score"):
        aggregates.interval_estimates(np.array([[0.5, np.nan], [0.4, np.nan]]))
    with pytest.raises(ValueError, match=r"scores must be \[seeds x cells\], got shape \(3,\)"):
        aggregates.interval_estimates(np.ones(3))


# ---------------------------------------------------------------- held to rliable
@pytest.fixture(scope="module")
def suite():
    """[runs x tasks] scores with very different tasks (so a bootstrap that is not stratified by
    task gives visibly other CIs), in [0, 1.2] (so the optimality gap's clipping matters)."""
    rng = np.random.default_rng(7)
    return np.clip(np.linspace(0.1, 1.1, 6) + 0.15 * rng.standard_normal((5, 6)), 0, 1.2)


def within(ours, theirs, width, share=0.1):
    """Two bootstrap bounds agree: closer than `share` of the CI's width (the Monte-Carlo error of a
    percentile bound with a few thousand resamples is ~1-2 % of it)."""
    return abs(ours - theirs) <= share * width


def test_aggregates_agree_with_rliable(suite, legacy_seed):
    library, metrics = rliable()
    funcs = {"median": metrics.aggregate_median, "iqm": metrics.aggregate_iqm, "mean": metrics.aggregate_mean,
             "optimality_gap": metrics.aggregate_optimality_gap}
    points, intervals = library.get_interval_estimates(
        {"x": suite}, lambda x: np.array([funcs[n](x) for n in aggregates.AGGREGATES]), reps=3000)
    ours = aggregates.interval_estimates(suite, reps=20_000)
    iid = stats.bootstrap_ci([suite.ravel()], lambda x, axis: x.mean(axis=axis), reps=20_000)   # not stratified
    for k, name in enumerate(aggregates.AGGREGATES):
        point, low, high = ours[name]
        assert point == pytest.approx(points["x"][k], rel=1e-12, abs=1e-15), name
        width = intervals["x"][1, k] - intervals["x"][0, k]
        assert within(low, intervals["x"][0, k], width) and within(high, intervals["x"][1, k], width), \
            (name, (low, high), intervals["x"][:, k])
    assert stats.iqm(suite.ravel()) == pytest.approx(metrics.aggregate_iqm(suite), rel=1e-12)
    # the tolerance tells a stratified bootstrap from a plain one: the latter is far outside it
    width = intervals["x"][1, 2] - intervals["x"][0, 2]
    assert not within(iid[0], intervals["x"][0, 2], width)
    # statistics.md's IQM CI (stats.bootstrap_ci, one stratum per task) is the same interval
    low, high = stats.bootstrap_ci(list(suite.T), reps=20_000)
    width = intervals["x"][1, 1] - intervals["x"][0, 1]
    assert within(low, intervals["x"][0, 1], width) and within(high, intervals["x"][1, 1], width)


def test_performance_profiles_agree_with_rliable(suite, legacy_seed):
    library, _ = rliable()
    taus = np.linspace(0, 1.2, 13)
    profiles, cis = library.create_performance_profile({"x": suite}, taus, reps=2000)
    profile, low, high = aggregates.performance_profile(suite, taus, reps=4000)
    np.testing.assert_array_equal(profile, profiles["x"])
    step = 1 / suite.size   # the profile moves in steps of one run
    assert np.abs(low - cis["x"][0]).max() <= 2 * step and np.abs(high - cis["x"][1]).max() <= 2 * step


def test_probability_of_improvement_agrees_with_rliable(suite, legacy_seed):
    library, metrics = rliable()
    other = suite[:, :3] - 0.1
    x, y = suite[:, :3], np.vstack([other, other[:2] + 0.05])       # 5 and 7 runs: resampled independently
    assert stats.mean_poi(list(zip(x.T, y.T))) == pytest.approx(metrics.probability_of_improvement(x, y), rel=1e-12)
    points, intervals = library.get_interval_estimates(
        {"xy": [x, y]}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=1000)
    low, high = stats.poi_ci(list(zip(x.T, y.T)), reps=20_000)
    width = intervals["xy"][1, 0] - intervals["xy"][0, 0]
    assert within(low, intervals["xy"][0, 0], width) and within(high, intervals["xy"][1, 0], width), \
        ((low, high), intervals["xy"][:, 0])


def test_an_unreadable_episodes_file_is_warned_about_and_the_means_used(tmp_path):
    rng = np.random.default_rng(1)
    results, _ = write_run(tmp_path, rng, "monoped", 5, "nominal", "mc", 0)
    (tmp_path / "monoped" / "nominal" / "5hz" / "mc" / "seed0" / "episodes.csv").write_text("policy,episode\n")
    build_report([tmp_path], tmp_path / "out")
    missing = (tmp_path / "out" / "missing.md").read_text()
    assert "1 run(s) with an unreadable episodes.csv" in missing and "no column return" in missing
    data = json.loads((tmp_path / "out" / "marl_eval.json").read_text())
    absolute = data["monoped"]["5hz_nominal"]["mc"]["seed_0"]["absolute_metrics"]
    assert absolute["normalized_return"] == [results["normalized_return_mean"]]
