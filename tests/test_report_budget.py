"""The report's budget page (muscoord.report.budget) and body-mass page (muscoord.report.mass)."""

import csv
import json
import math

import numpy as np
import pytest
from omegaconf import OmegaConf

from muscoord.report import build_report, find_runs
from muscoord.report.budget import area_under_curve, frames_to_threshold, seed_values, value_at_budget_fraction

FRAMES = list(range(1000, 10001, 1000))
SUCCESS = [0, 0, 0.2, 0.5, 0.8, 0.9, 1, 1, 1, 1]   # first >= 0.8 at 5000


def test_frames_to_threshold():
    assert frames_to_threshold(FRAMES, SUCCESS) == 5000
    assert frames_to_threshold(FRAMES, SUCCESS, 0.8, budget=5000) == 5000
    assert frames_to_threshold(FRAMES, SUCCESS, 0.8, budget=4999) == math.inf       # past the budget: never
    assert frames_to_threshold(FRAMES, [0, 0.1, 0.3, 0.79, 0.5, 0.7, 0.6, 0.79, 0.2, 0.0]) == math.inf
    assert frames_to_threshold(FRAMES[::-1], SUCCESS[::-1]) == 5000                 # order of rows does not matter
    assert frames_to_threshold([1000, 2000, 3000], [None, 0.9, 1.0]) == 2000        # empty values skipped
    assert frames_to_threshold([], []) == math.inf


def test_value_at_budget_fraction():
    assert value_at_budget_fraction(FRAMES, SUCCESS, 0.25, 10000) == 0.0    # 2500 -> the 2000 row
    assert value_at_budget_fraction(FRAMES, [f / 1000 for f in FRAMES], 0.25, 10000) == 2.0
    assert value_at_budget_fraction(FRAMES, SUCCESS, 0.5, 10000) == 0.8     # 5000 row itself
    assert value_at_budget_fraction(FRAMES, SUCCESS, 1.0, 10000) == 1.0
    assert value_at_budget_fraction(FRAMES, SUCCESS, 0.05, 10000) is None   # no evaluation that early
    assert value_at_budget_fraction([1000, 2000, 3000], [0.1, None, 0.3], 0.25, 10000) == 0.1


def test_area_under_curve():
    assert area_under_curve([0, 2500, 5000, 7500, 10000], [0, 0.25, 0.5, 0.75, 1]) == 0.5
    assert area_under_curve([0, 10000], [0, 1]) == 0.5
    assert area_under_curve(FRAMES, np.linspace(0, 1, 10)) == pytest.approx(0.5, abs=1e-15)
    # steps: by hand (0 + 1000 * 0.5 + 1000 + 1000) / 4000 = 0.625
    assert area_under_curve([0, 1000, 2000, 3000, 4000], [0, 0, 1, 1, 1]) == 0.625
    # uneven spacing: (1000 * 0.5 + 3000 * 1) / 4000 = 0.875
    assert area_under_curve([0, 1000, 4000], [0, 1, 1]) == 0.875
    assert area_under_curve([3000], [0.4]) == 0.4
    assert area_under_curve([], []) is None
    assert area_under_curve([0, 1000, 2000], [0.5, None, 0.5]) == 0.5


def write_run(root, sub, *, ctrl="mc", seed=0, freq=3, obs="nominal", density=4500.0, mass_scale=None,
              success=SUCCESS, returns=None, speed=0.5, results=True, stochastic=True, mass_kg=None):
    """A run folder: 10 evaluations at 1000..10000 frames (metrics row every 500 frames)."""
    folder = root / sub
    folder.mkdir(parents=True)
    task = {"name": "monoped", "density": density}
    if mass_scale is not None:
        task["mass_scale"] = mass_scale
    cfg = {"task": task, "controller": {"tag": ctrl}, "obs": {"name": obs}, "freq": freq, "seed": seed,
           "total_frames": 10000, "eval": {"interval": 1000}}
    OmegaConf.save(OmegaConf.create(cfg), folder / "config.yaml")
    returns = [f / 10000 for f in FRAMES] if returns is None else returns
    evals = {f: (r, s) for f, r, s in zip(FRAMES, returns, success)}
    with (folder / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frames", "eval_return", "eval_normalized_return", "eval_return_std", "eval_success_rate",
                    "eval_forward_speed"])
        for frames in range(500, 10001, 500):
            r, s = evals.get(frames, ("", ""))
            w.writerow([frames, "", r, "", s, speed if frames in evals else ""])
    if results:
        res = {"episodes": 100, "success_rate": 0.95, "normalized_return_mean": 0.9, "normalized_return_std": 0.05,
               "forward_speed_mean": 1.25, "total_frames": 10000}
        if stochastic:
            res.update(stochastic_success_rate=0.75, stochastic_normalized_return_mean=0.7,
                       stochastic_forward_speed_mean=1.0)
        if mass_kg is not None:
            res.update(body_mass_kg=mass_kg, density=density, mass_scale=mass_scale or 1.0)
        (folder / "results.json").write_text(json.dumps(res))
    return folder


def read_csv(path):
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_seed_values_of_one_run(tmp_path):
    write_run(tmp_path, "run", speed=0.25)
    v = seed_values(find_runs(tmp_path)[0])
    assert (v["success_25"], v["success_50"], v["success_100"]) == (0.0, 80.0, 95.0)   # %, 100 %: results.json
    assert (v["normalized_return_25"], v["normalized_return_50"], v["normalized_return_100"]) == (0.2, 0.5, 0.9)
    assert (v["forward_speed_25"], v["forward_speed_50"], v["forward_speed_100"]) == (0.25, 0.25, 1.25)
    assert (v["stochastic_success_100"], v["stochastic_forward_speed_100"]) == (75.0, 1.0)
    assert v["frames_to_80"] == 5000
    # returns f / 10000 from 1000 to 10000: mean height (0.1 + 1.0) / 2
    assert v["auc_normalized_return"] == pytest.approx(0.55, abs=1e-15)


def test_budget_page_end_to_end(tmp_path):
    never = [0.1] * 10
    write_run(tmp_path, "mc/seed0", seed=0)
    write_run(tmp_path, "mc/seed1", seed=1, success=[0, 0, 0, 0, 0, 0, 0.8, 1, 1, 1])   # reaches at 7000
    write_run(tmp_path, "mo/seed0", ctrl="mo", seed=0, success=never, stochastic=False)  # older results.json
    write_run(tmp_path, "mo/seed1", ctrl="mo", seed=1, success=never, stochastic=False)
    write_run(tmp_path, "fi300/seed0", ctrl="fi300", seed=0, success=never, results=False)  # unfinished: left out
    build_report([tmp_path], tmp_path / "out")
    rows = {r["controller"]: r for r in read_csv(tmp_path / "out" / "budget.csv")}
    assert set(rows) == {"mc", "mo"}
    mc, mo = rows["mc"], rows["mo"]
    assert (mc["seeds"], mc["total_frames"]) == ("2", "10000")
    assert float(mc["success_50"]) == 40.0 and mc["success_50_n"] == "2"        # seeds 80 % and 0 % at 5000
    assert float(mc["frames_to_80"]) == 6000.0 and mc["frames_to_80_reached"] == "2"   # median of 5000, 7000
    assert float(mc["frames_to_80_ci_low"]) == 5000 and float(mc["frames_to_80_ci_high"]) == 7000
    assert float(mc["success_50_ci_low"]) <= 40.0 <= float(mc["success_50_ci_high"])
    assert float(mc["stochastic_success_100"]) == 75.0 and float(mc["forward_speed_100"]) == 1.25
    assert mo["frames_to_80"] == "inf" and mo["frames_to_80_reached"] == "0"
    assert mo["stochastic_success_100"] == "" and mo["stochastic_success_100_n"] == "0"
    text = (tmp_path / "out" / "budget.md").read_text()
    assert "| 3 Hz nominal | MC | 2 | 10000 | 0.0 [0.0, 0.0] · 0.50 m/s | 40.0 [" in text
    assert "| 95.0 [95.0, 95.0] · 1.25 m/s | 75.0 [75.0, 75.0] · 1.00 m/s |" in text
    assert "| 6000 [5000, 7000] (2/2) |" in text
    mo_line = next(line for line in text.splitlines() if line.startswith("| 3 Hz nominal | MO | 2 | 10000"))
    assert mo_line.endswith("| – |")            # no stochastic evaluation in older runs
    assert "| never [never, never] (0/2) |" in text
    assert "budget.md" in (tmp_path / "out" / "README.md").read_text()
    assert not (tmp_path / "out" / "mass_sensitivity.md").exists()   # one body: no mass page


def test_runs_differing_only_in_density_are_kept_apart(tmp_path):
    write_run(tmp_path, "density1000/seed0", density=1000.0)
    write_run(tmp_path, "density4500/seed0", density=4500.0)
    write_run(tmp_path, "old/seed0", density=2250.0, mass_scale=2.0)    # the same body as 4500 x 1
    runs = find_runs(tmp_path)
    assert sorted(r.body for r in runs) == [1000.0, 4500.0, 4500.0]
    build_report([tmp_path], tmp_path / "out")
    missing = (tmp_path / "out" / "missing.md").read_text()
    assert "2 run folders for monoped 3 Hz nominal MC seed 0, density x mass_scale 4500," in missing
    assert missing.count("run folders for") == 1       # 1000 is no duplicate of 4500


@pytest.fixture(scope="module")
def mass_study(tmp_path_factory):
    """MC and FI300 at 3 Hz nominal, densities 1000, 2000, 4500 (kg reported at 4500 only), seeds 0, 1,
    and a main grid at 4500: MC at 20 Hz nominal, seeds 0, 1."""
    root = tmp_path_factory.mktemp("mass")
    for density in (1000.0, 2000.0, 4500.0):
        for ctrl in ("mc", "fi300"):
            for seed in (0, 1):
                cross = {1000.0: 3, 2000.0: 5, 4500.0: 7}[density] + seed   # index of the 80 % evaluation
                success = [0.5] * cross + [0.9] * (10 - cross) if ctrl == "mc" else [0.1] * 10
                write_run(root, f"monoped/nominal/3hz/{ctrl}/density{density:g}/seed{seed}", ctrl=ctrl, seed=seed,
                          density=density, success=success, mass_kg=71.0 if density == 4500.0 else None)
    for seed in (0, 1):
        write_run(root, f"monoped/nominal/20hz/mc/seed{seed}", freq=20, seed=seed, mass_kg=71.0)
    summary = build_report([root])
    return root, summary


def test_mass_page_is_written(mass_study):
    root, summary = mass_study
    out = root / "report"
    assert summary.runs == 14 and summary.missing_cells == 2    # main grid: 20 Hz lacks FI300 seeds 0, 1
    assert (out / "mass_sensitivity.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "mass_sensitivity.pdf").stat().st_size > 0
    text = (out / "mass_sensitivity.md").read_text()
    assert "## monoped 3 Hz nominal" in text and "20 Hz" not in text
    # kg: 71 at 4500, scaled for the runs without body_mass_kg: 1000 -> 15.78, 2000 -> 31.56
    # MC frames to 80 %: density 1000 seeds at 4000, 5000 -> median 4500; FI300 never
    assert "| MC | 1000 | 15.78 | 2 | 95.0 [95.0, 95.0] · 1.25 m/s | 4500 (2/2) |" in text
    assert "| MC | 4500 (main) | 71.00 | 2 |" in text and "| 8500 (2/2) |" in text
    assert "| FI300 | 2000 | 31.56 | 2 | 95.0 [95.0, 95.0] · 1.25 m/s | never (0/2) |" in text


def test_main_tables_use_the_main_body_only(mass_study):
    root, _ = mass_study
    out = root / "report"
    rows = read_csv(out / "success_rate.csv")
    assert {(r["freq"], r["MC_seeds"]) for r in rows} == {("20", "2"), ("3", "2")}   # 4500 only, not 6 seeds
    budget = {(r["freq"], r["controller"]): r for r in read_csv(out / "budget.csv")}
    assert float(budget[("3", "mc")]["frames_to_80"]) == 8500.0     # density 4500: 8000 and 9000
    readme = (out / "README.md").read_text()
    assert "density x mass_scale = 4500 kg/m³ (6 runs)" in readme and "mass_sensitivity.md" in readme
    assert "run folders for" not in (out / "missing.md").read_text()
    runs = read_csv(out / "runs.csv")
    assert sorted({r["density"] for r in runs}) == ["1000.0", "2000.0", "4500.0"]
