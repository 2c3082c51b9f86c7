"""The headline row's page (muscoord.report.fidelity, runners.fidelity): publish a run tree, score
an exported policy as a run folder, rebuild the page from the published files alone."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from muscoord.config import CONF_DIR, ConfigError
from muscoord.evaluation import eval_seeds
from muscoord.policies import POLICY, load_policy
from muscoord.publish import publish
from muscoord.report import fidelity
from muscoord.threads import eval_threads
from runners import evaluate
from runners import fidelity as runner
from tests.conftest import train_tiny_run

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A real run (tiny nets, 200 frames) in a fidelity-shaped tree: <root>/monoped/substituted/5hz/mc/seed0."""
    root = tmp_path_factory.mktemp("fidelity_runs")
    run = root / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
    train_tiny_run(run, ["obs=substituted", "eval.final_episodes=2", "eval.at_frames=[100,200]"])
    return root, run


def test_publish_copies_evaluations_and_the_actor_never_a_checkpoint(tiny_run, tmp_path):
    root, run = tiny_run
    dest = tmp_path / "published"
    done = publish(root, dest)
    member = dest / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
    assert done == [member]
    names = sorted(str(p.relative_to(member)) for p in member.rglob("*") if p.is_file())
    assert names == ["config.yaml", POLICY, "results_at/100.episodes.csv", "results_at/100.json",
                     "results_at/200.episodes.csv", "results_at/200.json"]
    assert (member / POLICY).stat().st_size < 1_000_000
    saved = torch.load(member / POLICY, weights_only=True)
    assert set(saved) == {"format", "frames", "obs_dim", "action_dim", "hidden", "mlp"} and saved["frames"] == 200
    # the exported actor acts exactly as the run's own
    cfg_a, policy_a, frames_a = load_policy(run)
    cfg_b, policy_b, frames_b = load_policy(member)
    obs = torch.randn(5, saved["obs_dim"])
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = policy_a(TensorDict({"observation": obs}, [5]))["action"]
        b = policy_b(TensorDict({"observation": obs}, [5]))["action"]
    assert frames_a == frames_b == 200 and torch.equal(a, b)


def test_publish_writes_the_threads_the_evaluations_computed_on_into_each_config(tiny_run, tmp_path):
    """A resumed run keeps its first start's config.yaml, so it may lack the eval.num_threads a later
    start evaluated on (2026-12-25: the second fidelity run's said algo.num_threads=2 and no eval
    threads, and runners.evaluate scored its exported 500k on 2 threads: 29 %, the run's 30 %).
    publish(eval_threads=n) writes eval.num_threads: n and leaves the rest of the config as it was;
    runners.fidelity publishes with EVAL_THREADS, which every stage evaluates on."""
    root, run = tiny_run
    for policies in (True, False):
        dest = tmp_path / f"published{policies}"
        publish(root, dest, policies=policies, eval_threads=3)
        member = dest / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
        saved, published = OmegaConf.load(run / "config.yaml"), OmegaConf.load(member / "config.yaml")
        assert saved.eval.get("num_threads") is None and published.eval.num_threads == 3
        assert eval_threads(published) == 3
        published.eval.num_threads = None
        assert OmegaConf.to_container(published) == OmegaConf.to_container(saved)
    publish(root, tmp_path / "as_saved")
    assert (tmp_path / "as_saved" / run.relative_to(root) / "config.yaml").read_bytes() == (run / "config.yaml").read_bytes()
    # every command of every stage evaluates on EVAL_THREADS: eval.num_threads, else algo.num_threads
    commands = [c for stage in runner.stages(tmp_path / "runs") for chain in stage.values() for c in chain]
    for command in commands:
        given = dict(o.split("=", 1) for o in command if "=" in o)
        assert int(given.get("eval.num_threads", given.get("algo.num_threads"))) == runner.EVAL_THREADS, command


def test_publish_goes_on_while_the_ablations_have_only_started(tiny_run, tmp_path, capsys):
    """An ablation's runs exist (config.yaml, no results_at/) before their first budget: the row
    is published all the same, and the ablations once one of them has a budget."""
    root, _ = tiny_run
    runs = tmp_path / "fidelity"
    shutil.copytree(root, runs)
    begun = tmp_path / "fidelity_ablations" / "long_horizon" / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
    begun.mkdir(parents=True)
    shutil.copyfile(runs / "monoped" / "substituted" / "5hz" / "mc" / "seed0" / "config.yaml", begun / "config.yaml")
    dest = tmp_path / "published"
    runner.main(["publish", str(runs), "--to", str(dest)])
    assert capsys.readouterr().out.strip() == f"{dest}: 1 runs published (config.yaml, results_at/, policy.pt)"
    assert not (dest / fidelity.ABLATIONS_DIR).exists()
    shutil.rmtree(begun.parents[3])
    shutil.copytree(runs / "monoped", begun.parents[3])  # the ablation's run with its first budgets
    runner.main(["publish", str(runs), "--to", str(dest)])
    assert capsys.readouterr().out.strip() == f"{dest}: 2 runs published (config.yaml, results_at/, policy.pt)"
    assert (dest / fidelity.ABLATIONS_DIR / "long_horizon" / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
            / "results_at" / "200.json").is_file()


def test_evaluate_scores_an_exported_policy_as_its_run(tiny_run, tmp_path, capsys):
    root, run = tiny_run
    dest = tmp_path / "published"
    publish(root, dest)
    member = dest / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
    here = evaluate.main([f"run={member}", "episodes=2", f"out={tmp_path / 'exported.json'}"])
    there = evaluate.main([f"run={run}", "episodes=2", f"out={tmp_path / 'run.json'}"])
    assert here["trained_frames"] == there["trained_frames"] == 200
    for key in ("success_rate", "normalized_return_mean", "forward_speed_mean", "eval_seed"):
        assert here[key] == there[key], key


def test_evaluate_on_the_runs_final_terrains_gives_its_budget_evaluation_again(tmp_path, monkeypatch):
    """seed=<final seed> episodes=<final_episodes>: runners.evaluate computes the run's own full
    evaluation at its last budget, the deterministic and the stochastic one, to the last digit
    (sampled actions from the run's seed; before, from whatever torch's generator held), on the
    run's torch threads (algo.num_threads=1 here, with 3 set before), and restores the threads."""
    run = train_tiny_run(tmp_path / "run", ["obs=substituted", "eval.episodes=2", "eval.final_episodes=2",
                                            "eval.final_stochastic=true", "algo.num_threads=1", "seed=2"])
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    torch.manual_seed(12345)  # whatever the generator holds must not matter
    budget = json.loads((run / "results_at" / "200.json").read_text())
    final = str(eval_seeds(2, 1_000_000).final)
    threads = []
    real = evaluate.evaluate
    monkeypatch.setattr(evaluate, "evaluate", lambda *a, **k: threads.append(torch.get_num_threads()) or real(*a, **k))
    try:
        same = evaluate.main([f"run={run}", f"seed={final}", "episodes=2", f"out={tmp_path / 'd.json'}"])
        sampled = evaluate.main([f"run={run}", f"seed={final}", "episodes=2", "stochastic=true",
                                 f"out={tmp_path / 's.json'}"])
        assert threads == [1, 1] and torch.get_num_threads() == 3
    finally:
        torch.set_num_threads(before)
    for key in ("success_rate", "normalized_return_mean", "normalized_return_std", "forward_speed_mean"):
        assert same[key] == budget[key], key
        assert sampled[key] == budget[f"stochastic_{key}"], key
    assert sampled["normalized_return_mean"] != same["normalized_return_mean"]  # the sampled policy did run


def test_publish_keeps_the_policy_of_a_budget_between_budgets(tiny_run, tmp_path):
    """policy.pt is re-exported only where the run's latest checkpoint is at an evaluated budget."""
    root, run = tiny_run
    runs = tmp_path / "runs"
    shutil.copytree(root, runs)
    member = tmp_path / "p" / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
    publish(runs, tmp_path / "p")
    assert torch.load(member / POLICY, weights_only=True)["frames"] == 200
    (member / POLICY).write_bytes(b"published before")
    publish(runs, tmp_path / "p")                     # checkpoint at 200, a budget: exported again
    assert torch.load(member / POLICY, weights_only=True)["frames"] == 200
    (member / POLICY).write_bytes(b"published before")
    copied = runs / "monoped" / "substituted" / "5hz" / "mc" / "seed0" / "results_at"
    for f in [*copied.glob("200.*"), *(member / "results_at").glob("200.*")]:  # the checkpoint now lies
        f.unlink()                                                                # past the last budget (100)
    publish(runs, tmp_path / "p")
    assert (member / POLICY).read_bytes() == b"published before"
    assert sorted(p.name for p in (member / "results_at").iterdir()) == ["100.episodes.csv", "100.json"]


def test_publish_refuses_to_delete_budgets_another_run_published(tiny_run, tmp_path):
    """A run started again (a new machine) has fewer budgets than the one published before: publishing
    it over the old one would delete the old one's evaluations, so nothing is written and it says so."""
    root, _ = tiny_run
    runs = tmp_path / "runs"
    shutil.copytree(root, runs)
    publish(runs, tmp_path / "p")
    member = tmp_path / "p" / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
    before = {f.name: f.read_bytes() for f in (member / "results_at").iterdir()}
    for f in (runs / "monoped" / "substituted" / "5hz" / "mc" / "seed0" / "results_at").glob("200.*"):
        f.unlink()
    with pytest.raises(ConfigError, match=r"holds budgets \[200\] that .* has not evaluated .* publish into another"):
        publish(runs, tmp_path / "p")
    assert {f.name: f.read_bytes() for f in (member / "results_at").iterdir()} == before


def test_an_unreadable_exported_policy_is_one_line(tiny_run, tmp_path):
    root, _ = tiny_run
    publish(root, tmp_path / "p")
    member = tmp_path / "p" / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
    (member / POLICY).write_bytes(b"torn")
    with pytest.raises(ConfigError, match="is not a readable exported policy"):
        load_policy(member)


def _published(root: Path, tag: str, seed: int, budgets: dict[int, tuple[float, float]]) -> None:
    """A published run folder without a policy: config.yaml and results_at/<b>.json."""
    folder = root / "monoped" / "substituted" / "5hz" / tag / f"seed{seed}"
    (folder / "results_at").mkdir(parents=True)
    cfg = {"task": {"name": "monoped"}, "controller": {"tag": tag}, "obs": {"name": "substituted"}, "freq": 5,
           "seed": seed}
    OmegaConf.save(OmegaConf.create(cfg), folder / "config.yaml")
    for b, (success, ret) in budgets.items():
        (folder / "results_at" / f"{b}.json").write_text(json.dumps(
            {"success_rate": success, "normalized_return_mean": ret, "episodes": 100}))


@pytest.fixture
def published(tmp_path):
    root = tmp_path / "published"
    for seed in range(5):
        wobble = 0.01 * (seed - 2)
        _published(root, "mc", seed, {100_000: (0.30 + wobble, 0.45), 200_000: (0.60 + wobble, 0.60),
                                      300_000: (0.90 + wobble, 0.80)})
        _published(root, "mo", seed, {100_000: (0.20 + wobble, 0.40), 200_000: (0.21 + wobble, 0.41)})
        _published(root, "fi300", seed, {100_000: (0.0, 0.08 + wobble)})
    _published(root, "mc", 9, {100_000: (0.5, 0.5)})   # a seed without 200k: 200k and 300k are not whole for MC
    shutil.rmtree(root / "monoped" / "substituted" / "5hz" / "mc" / "seed9")
    return root


def test_read_counts_whole_budgets_only(published):
    table = fidelity.read(published)
    assert list(table) == ["mc", "mo", "fi300"]
    assert table["mc"].budgets == [100_000, 200_000, 300_000] and table["mo"].budgets == [100_000, 200_000]
    _published(published, "mc", 7, {100_000: (0.5, 0.5)})
    assert fidelity.read(published)["mc"].budgets == [100_000]     # seed 7 has no 200k: not whole there


def test_page_is_rebuilt_from_the_published_files(published, tmp_path):
    page = tmp_path / "fidelity.md"
    page.write_text(f"# Fidelity\n\nprose above\n\n{fidelity.BEGIN}\nold\n{fidelity.END}\n\nprose below\n")
    runner.main(["page", "--from", str(published), "--page", str(page), "--figure", str(tmp_path / "f.png")])
    text = page.read_text()
    assert text.startswith("# Fidelity\n\nprose above\n\n") and text.endswith("\n\nprose below\n")
    assert "old" not in text and (tmp_path / "f.png").stat().st_size > 20_000
    # the row beside the paper: MC 90 % at 300k against 95.8 (within 15), still rising
    assert "| MC | 300k | 5 | 90.0 [" in text and "| 95.8 | -5.8 | 60.0 |" in text
    assert "| rising | yes |" in text
    assert "| MO | 200k | 5 | 21.0 [" in text and "| 23.0 | -2.0 |" in text
    assert "- MC: 90.0 % at 300k against the paper's 95.8 % (-5.8 points, within ±15); rising at 300k; its " \
           "target is 1M: interim." in text
    assert "- MO: 21.0 % at 200k" in text and "its target is 300k: interim." in text
    assert "**Not yet known**" in text
    # every seed's line, the spread per budget
    assert "| 100k | 28 (0.450) | 29 (0.450) | 30 (0.450) | 31 (0.450) | 32 (0.450) | 4 |" in text
    again = page.read_text()
    runner.main(["page", "--from", str(published), "--page", str(page), "--figure", str(tmp_path / "f.png")])
    assert page.read_text() == again                                   # the same files, the same page


def test_conclusion_reads_reproduced_or_not_at_the_targets(published):
    for seed in range(5):
        for tag, (s, r) in {"mo": (0.22, 0.42), "fi300": (0.0, 0.08)}.items():
            path = published / "monoped" / "substituted" / "5hz" / tag / f"seed{seed}" / "results_at"
            (path / "300000.json").write_text(json.dumps({"success_rate": s, "normalized_return_mean": r}))
            if tag == "fi300":
                (path / "200000.json").write_text(json.dumps({"success_rate": s, "normalized_return_mean": r}))
        path = published / "monoped" / "substituted" / "5hz" / "mc" / f"seed{seed}" / "results_at"
        (path / "1000000.json").write_text(json.dumps({"success_rate": 0.40, "normalized_return_mean": 0.5}))
    lines = fidelity.conclusion(fidelity.read(published))
    assert lines[-1] == "**The row is not reproduced** within ±15 points at the target budgets: MC outside at its target."
    assert lines[0].startswith("- MC: 40.0 % at 1M against the paper's 95.8 % (-55.8 points, outside ±15)")
    for seed in range(5):            # MC short of its target: MO's miss decides the row, MC's cell stays open
        (published / "monoped" / "substituted" / "5hz" / "mc" / f"seed{seed}" / "results_at" / "1000000.json").unlink()
        (published / "monoped" / "substituted" / "5hz" / "mo" / f"seed{seed}" / "results_at" / "300000.json").write_text(
            json.dumps({"success_rate": 0.0, "normalized_return_mean": 0.08}))
    lines = fidelity.conclusion(fidelity.read(published))
    assert lines[-1] == ("**The row is not reproduced** within ±15 points at the target budgets: MO outside at "
                         "its target. Still open, short of their targets: MC at 1M.")


def test_conclusion_gives_the_mean_of_the_last_budgets_and_says_whether_seeds_still_swing(published):
    """Issue 27 item 4: beside the value at the largest budget, the mean over the last LAST budgets, and
    the seed that falls and rises by SWING points or more between them, else the one whose success spans
    SWING points or more one way; else how little the seeds move."""
    lines = fidelity.conclusion(fidelity.read(published))
    # MC: every seed rises 30 points a budget (28, 58, 88 % for seed 0): it moves, it does not swing
    assert lines[0].endswith(" Over its last 3 budgets (100k, 200k, 300k): 60.0 % on average; its seeds still "
                             "move by tens of points between them (seed 0: 28, 58, 88 %)."), lines[0]
    # MO: 1 point a budget
    assert lines[1].endswith(" Over its last 2 budgets (100k, 200k): 20.5 % on average; no seed moves by more "
                             "than 1 point between them."), lines[1]
    assert lines[2].endswith("its target is 300k: interim.")      # FI300: one budget, nothing to say
    # MC at 400k, seed 3 over its last 3 budgets 11, 91, 95 %: the widest range, one way (a move, no swing)
    path = published / "monoped" / "substituted" / "5hz" / "mc" / "seed3" / "results_at"
    (path / "200000.json").write_text(json.dumps({"success_rate": 0.11, "normalized_return_mean": 0.3}))
    (path / "400000.json").write_text(json.dumps({"success_rate": 0.95, "normalized_return_mean": 0.9}))
    for seed in (0, 1, 2, 4):
        path = published / "monoped" / "substituted" / "5hz" / "mc" / f"seed{seed}" / "results_at"
        (path / "400000.json").write_text(json.dumps({"success_rate": 0.90, "normalized_return_mean": 0.8}))
    table = fidelity.read(published)
    assert fidelity.widest_swing(table["mc"]) == (pytest.approx(84.0), 3, pytest.approx([11.0, 91.0, 95.0]), False)
    lines = fidelity.conclusion(table)
    assert "(200k, 300k, 400k)" in lines[0] and "its seeds still move by tens of points between them (seed 3: " \
        "11, 91, 95 %)." in lines[0], lines[0]
    # seed 1 falls 30 points and rises 61 (59, 29, 90 %): a swing, named before seed 3's wider rise
    (path.parent.parent / "seed1" / "results_at" / "300000.json").write_text(
        json.dumps({"success_rate": 0.29, "normalized_return_mean": 0.5}))
    lines = fidelity.conclusion(fidelity.read(published))
    assert "its seeds still swing down and up by tens of points between them (seed 1: 59, 29, 90 %)." in lines[0]


def test_a_run_shows_the_controllers_it_lacks_from_the_run_it_repeats_labelled_as_that_runs(published, tmp_path):
    """--fill-from: a run with MC alone (a restarted run) reads MO and FI300 from the run it repeats, labelled
    as that run's in every table, the figure's legend and the conclusion, which then reads the whole row;
    a controller it has a whole budget of stays its own."""
    second = tmp_path / "second"
    for seed in range(5):
        _published(second, "mc", seed, {100_000: (0.50, 0.55), 1_000_000: (0.88 + 0.01 * (seed - 2), 0.80)})
    _published(second, "fi300", 0, {})   # a run begun, no budget: not whole, so the other's is shown
    table, borrowed = fidelity.fill(fidelity.read(second), fidelity.read(published), "the first run")
    assert list(table) == ["mc", "mo", "fi300"] and borrowed == {"mo": "the first run", "fi300": "the first run"}
    assert table["mc"].budgets == [100_000, 1_000_000]                    # its own MC, not the other's
    assert table["mo"].budgets == [100_000, 200_000] and table["fi300"].budgets == [100_000]   # the other's
    for seed in range(5):                 # the other run's MO reaches its target, 300k, far below the paper
        (published / "monoped" / "substituted" / "5hz" / "mo" / f"seed{seed}" / "results_at" / "300000.json"
         ).write_text(json.dumps({"success_rate": 0.0, "normalized_return_mean": 0.08}))
    page = tmp_path / "second.md"
    page.write_text(f"{fidelity.BEGIN}\n{fidelity.END}\n")
    runner.main(["page", "--from", str(second), "--page", str(page), "--figure", str(tmp_path / "f.png"),
                 "--fill-from", str(published)])
    text = page.read_text()
    assert "| MC | 1M | 5 | 88.0 [" in text and "| MO (published's) | 300k | 5 | 0.0 [" in text
    assert "| FI300 (published's) | 100k |" in text and "| MO (published's) | seed 0 |" in text
    assert "MO and FI300: published's budgets (its published files), where this run has no whole budget" in text
    assert "- MC: 88.0 % at 1M against the paper's 95.8 % (-7.8 points, within ±15); " in text
    assert "- MO (published's): 0.0 % at 300k against the paper's 23.0 % (-23.0 points, outside ±15)" in text
    assert ("**The row is not reproduced** within ±15 points at the target budgets: MO outside at its target. "
            "Still open, short of their targets: FI300 at 300k.") in text
    plain = tmp_path / "plain.md"
    plain.write_text(f"{fidelity.BEGIN}\n{fidelity.END}\n")
    runner.main(["page", "--from", str(second), "--page", str(plain), "--figure", str(tmp_path / "g.png")])
    assert "published's" not in plain.read_text() and "- MO: no whole budget published yet." in plain.read_text()
    assert (tmp_path / "f.png").read_bytes() != (tmp_path / "g.png").read_bytes()   # the figure draws them


def test_ablations_are_read_apart_and_paired_by_seed_against_mc(published, tmp_path):
    """An ablation's runs never count as MC's; each is MC at 200k minus MC with the change, per seed."""
    ablated = published / fidelity.ABLATIONS_DIR / "hopper_mass"
    for seed in (0, 1, 2, 3):                          # 4 seeds ran: they pair with MC's seeds 0-3
        _published(ablated, "mc", seed, {100_000: (0.5, 0.5), 200_000: (0.60 + 0.01 * (seed - 2) + 0.05 * seed, 0.70)})
    table = fidelity.read(published)
    assert table["mc"].seeds(200_000) == 5 and table["mc"].budgets == [100_000, 200_000, 300_000]
    found = fidelity.read_ablations(published)
    assert list(found) == ["hopper_mass"] and found["hopper_mass"].budgets == [100_000, 200_000]
    d = fidelity.paired_difference(table["mc"], found["hopper_mass"], 200_000, "success")
    assert d.n == 4 and d.value == pytest.approx(100 * 0.05 * 1.5) and d.low < d.value < d.high   # +0, +5, +10, +15
    page = tmp_path / "fidelity.md"
    page.write_text(f"{fidelity.BEGIN}\n{fidelity.END}\n")
    runner.main(["page", "--from", str(published), "--page", str(page), "--figure", str(tmp_path / "f.png")])
    text = page.read_text()
    assert "| hopper_mass | `task.density=1000` | 200k | 4 | 59.5 [" in text and "| +7.5 [" in text
    assert "| 0.600 [0.600, 0.600] | 0.700 [0.700, 0.700] | +0.100 [0.100, 0.100] |" in text
    plain = fidelity.figure(table, tmp_path / "plain.png").read_bytes()
    drawn = fidelity.figure(table, tmp_path / "drawn.png", found).read_bytes()
    assert drawn != plain and (tmp_path / "f.png").read_bytes() == drawn      # the page's figure draws the ablation
    assert "| hopper_ctrl_cost | `task.reward.ctrl_weight=9.877e-08` | – | 0 | not run yet |" in text


def test_an_ablation_short_of_its_budget_is_read_at_its_largest_shared_budget_labelled_interim(published, tmp_path):
    """Until it reaches 200k, an ablation is paired with MC at the largest budget both have, and says so."""
    ablated = published / fidelity.ABLATIONS_DIR / "long_horizon"
    for seed in range(5):                              # at 100k only: MC's 100k is 28-32 %, return 0.45
        _published(ablated, "mc", seed, {100_000: (0.40, 0.55)})
    table, found = fidelity.read(published), fidelity.read_ablations(published)
    assert fidelity.ablation_budget(table["mc"], found["long_horizon"]) == 100_000
    lines = fidelity.ablation_lines(table["mc"], found)
    row = next(line for line in lines if line.startswith("| long_horizon |"))
    assert row.startswith("| long_horizon | `algo.c_nu=0.1` | 100k (interim) | 5 | 30.0 [") and "| +10.0 [" in row
    assert "| +0.100 [0.100, 0.100] |" in row
    (ablated / "monoped" / "substituted" / "5hz" / "mc" / "seed0" / "results_at" / "200000.json").write_text(
        json.dumps({"success_rate": 0.5, "normalized_return_mean": 0.5}))     # one seed at 200k: not whole there
    assert fidelity.ablation_budget(table["mc"], fidelity.read_ablations(published)["long_horizon"]) == 100_000


def test_ablations_are_paired_with_each_other_by_seed_in_the_order_they_are_listed(published, tmp_path):
    """hopper_mass − hopper_ctrl_cost at 200k, seed by seed; a third at 100k only pairs there, interim."""
    root = published / fidelity.ABLATIONS_DIR
    for seed in range(5):
        _published(root / "hopper_mass", "mc", seed, {100_000: (0.5, 0.5), 200_000: (0.90 + 0.02 * seed, 0.80)})
        _published(root / "hopper_ctrl_cost", "mc", seed, {100_000: (0.4, 0.5), 200_000: (0.70, 0.75)})
        _published(root / "long_horizon", "mc", seed, {100_000: (0.30 + 0.01 * seed, 0.45)})
    text = "\n".join(fidelity.ablation_pair_lines(fidelity.read_ablations(published)))
    assert "| hopper_mass − hopper_ctrl_cost | 200k | 5 | 94.0 [" in text                 # 90-98 % minus 70 %
    assert "| 70.0 [70.0, 70.0] | +24.0 [" in text and "| +0.050 [0.050, 0.050] |" in text
    assert "| hopper_mass − long_horizon | 100k (interim) | 5 | 50.0 [50.0, 50.0] | 32.0 [" in text
    assert "| hopper_ctrl_cost − long_horizon | 100k (interim) | 5 |" in text and "| +8.0 [" in text
    assert "long_horizon −" not in text                                              # each pair once
    page = tmp_path / "fidelity.md"
    page.write_text(f"{fidelity.BEGIN}\n{fidelity.END}\n")
    runner.main(["page", "--from", str(published), "--page", str(page), "--figure", str(tmp_path / "f.png")])
    assert text in page.read_text()
    shutil.rmtree(root / "hopper_ctrl_cost")
    shutil.rmtree(root / "long_horizon")
    assert fidelity.ablation_pair_lines(fidelity.read_ablations(published)) == []     # one ablation: no pair


def test_an_ablation_trained_for_the_whole_row_is_drawn_beside_the_paper_and_our_default(published, tmp_path):
    """hopper_mass's MO and FI300 (ROW_ABLATIONS): its row at 200k against the paper's, paired with ours."""
    ablated = published / fidelity.ABLATIONS_DIR / "hopper_mass"
    for seed in range(5):
        _published(ablated, "mc", seed, {100_000: (0.5, 0.5), 200_000: (0.90, 0.80)})
        _published(ablated, "mo", seed, {100_000: (0.30, 0.40), 200_000: (0.30 + 0.01 * seed, 0.45)})
        _published(ablated, "fi300", seed, {100_000: (0.4, 0.3)})          # short of 200k: interim at 100k
    assert list(fidelity.read_ablations(published)) == ["hopper_mass"]                 # its MC: the MC table
    rows = fidelity.read_ablation_rows(published)
    assert list(rows) == ["hopper_mass"] and list(rows["hopper_mass"]) == ["mc", "mo", "fi300"]
    text = "\n".join(fidelity.ablation_row_lines(fidelity.read(published), rows))
    assert "**The row with hopper_mass** (`task.density=1000`)" in text
    assert "| MC | 200k | 5 | 90.0 [90.0, 90.0] | 95.8 | -5.8 | +30.0 [" in text                 # MC's own 60 % at 200k
    assert "| MO | 200k | 5 | 32.0 [" in text and "| 23.0 | +9.0 | +11.0 [" in text            # ours: 21 % at 200k
    assert "| FI300 | 100k (interim) | 5 | 40.0 [40.0, 40.0] | 0.0 | +40.0 | +40.0 [" in text
    assert text.rstrip().endswith("With hopper_mass: MC 90.0 % at 200k, MO 32.0 % at 200k, FI300 40.0 % at 100k, "
                                  "interim; 2 of 3 controllers within ±15 points of the paper's success.")
    page = tmp_path / "fidelity.md"
    page.write_text(f"{fidelity.BEGIN}\n{fidelity.END}\n")
    runner.main(["page", "--from", str(published), "--page", str(page), "--figure", str(tmp_path / "f.png")])
    assert text in page.read_text()
    shutil.rmtree(ablated / "monoped" / "substituted" / "5hz" / "mo")
    shutil.rmtree(ablated / "monoped" / "substituted" / "5hz" / "fi300")
    assert fidelity.read_ablation_rows(published) == {}                    # MC alone: no row table
    runner.main(["page", "--from", str(published), "--page", str(page), "--figure", str(tmp_path / "f.png")])
    assert "The row with" not in page.read_text()


def test_train_plans_mc_alone_on_both_cores_first_then_each_ablation_once_outside_the_sweep(tmp_path, capsys):
    runs = tmp_path / "fidelity"
    runner.main(["train", str(runs), "--dry-run"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (f"1 mc: -m runners.train -m experiment=fidelity controller=mc logger=none progress=false "
                        f"algo.precision={runner.PRECISION} algo.num_threads=2 eval.num_threads=1 "
                        f"hydra.sweep.dir={runs}")                                              # stage 1: MC to 1M alone
    assert not any(line.startswith("1 ") for line in lines[1:])
    first = [line for line in lines if line.startswith("2 mc: ")]
    second = [line for line in lines if line.startswith("2 mo_fi300: ")]
    assert len(lines) == 1 + len(first) + len(second)
    assert all(f"algo.precision={runner.PRECISION} " in line for line in lines)                 # one precision
    assert all("algo.num_threads=1 " in line for line in first + second)                        # one core each
    assert runner.ABLATIONS_LATER + runner.ABLATIONS_AGAIN == tuple(
        line.rsplit("/", 1)[1] for line in first)                                               # long_horizon first
    assert set(runner.ABLATIONS_LATER + runner.ABLATIONS_AGAIN) == set(fidelity.ABLATIONS)       # each ablation once
    for line, name in zip(first, runner.ABLATIONS_LATER + runner.ABLATIONS_AGAIN):
        assert line.endswith(f"hydra.sweep.dir={tmp_path / 'fidelity_ablations' / name}")
        assert "controller=mc total_frames=200000 " + " ".join(fidelity.ABLATIONS[name][0]) in line
    k = len(fidelity.ROW_ABLATIONS)
    for line, name in zip(second[:k], fidelity.ROW_ABLATIONS):                                  # hopper_mass's whole row
        assert ("controller=mo,fi300 total_frames=200000 " + " ".join(fidelity.ABLATIONS[name][0]) in line
                and line.endswith(f"hydra.sweep.dir={tmp_path / 'fidelity_ablations' / name}"))
    assert "controller=mo,fi300 total_frames=300000" in second[k]                               # then MO and FI300 to 300k
    assert "controller=mo,fi300" in second[-1] and "total_frames" not in second[-1]             # last: on to 1M
    assert len(second) == k + 2


def test_status_counts_each_step_of_each_chain_from_its_folders(tmp_path, capsys):
    runs = tmp_path / "fidelity"
    seed0 = runs / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
    seed0.mkdir(parents=True)
    (seed0 / "metrics.csv").write_text("frames,episodes\n500,1\n1234,2\n")
    runner.main(["status", str(runs)])
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines[:-1]] == (["stage 1, mc 1/1"] + [f"stage 2, mc {i}/3" for i in (1, 2, 3)]
                                                           + [f"stage 2, mo_fi300 {i}/3" for i in (1, 2, 3)])
    assert lines[-1] == "published: every finished budget is in docs/data/fidelity"   # nothing evaluated here
    assert lines[0] == (f"stage 1, mc 1/1: controller=mc algo.precision={runner.PRECISION} hydra.sweep.dir={runs}: "
                        f"5 runs: 0 done, 1 partial (at 1,234 frames), 4 pending")
    assert lines[1].endswith("long_horizon: 5 runs: 0 done, 0 partial, 5 pending") and "algo.c_nu=0.1" in lines[1]
    assert lines[2].endswith("hopper_mass: 5 runs: 0 done, 0 partial, 5 pending") and "task.density=1000" in lines[2]
    assert lines[4].endswith(": 10 runs: 0 done, 0 partial, 10 pending") and "task.density=1000" in lines[4]


def test_status_names_the_finished_budgets_not_yet_published(tiny_run, tmp_path):
    """A run and an ablation evaluated at 100 and 200 frames; the published folder holds the run's 100."""
    root, run = tiny_run
    runs = tmp_path / "fidelity2"
    shutil.copytree(root, runs)
    shutil.copytree(root, tmp_path / "fidelity2_ablations" / "hopper_mass")
    dest = tmp_path / "published"
    assert runner.publish_status(runs, dest) == (
        f"not yet published into {dest}: ablations/hopper_mass/monoped/substituted/5hz/mc 100 (1 run), "
        "ablations/hopper_mass/monoped/substituted/5hz/mc 200 (1 run), monoped/substituted/5hz/mc 100 (1 run), "
        "monoped/substituted/5hz/mc 200 (1 run); run `publish`")
    runner.main(["publish", str(runs), "--to", str(dest)])
    assert runner.publish_status(runs, dest) == f"published: every finished budget is in {dest}"
    (dest / "monoped" / "substituted" / "5hz" / "mc" / "seed0" / "results_at" / "200.json").unlink()
    assert runner.publish_status(runs, dest).endswith(": monoped/substituted/5hz/mc 200 (1 run); run `publish`")


def test_an_unknown_run_name_is_one_line_naming_the_known_ones(capsys):
    with pytest.raises(SystemExit) as e:
        runner.main(["page", "--name", "fidelity3"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--name 'fidelity3' is no published run; allowed: fidelity (" in err
    assert "fidelity2 (" in err


def test_status_read_by_a_reader_that_stops_early_ends_quietly(tmp_path):
    """`status RUNS | head -1`: the pipe closes before status writes; no error, no traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "runners.fidelity", "status", str(tmp_path / "fidelity")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    proc.stdout.close()  # before the interpreter has even started: its first line meets a closed pipe
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 0 and err == ""


def test_status_gives_a_partial_step_its_pace_and_hours_to_its_next_budgets(tmp_path, capsys):
    runs = tmp_path / "fidelity"
    seed0 = runs / "monoped" / "substituted" / "5hz" / "mc" / "seed0"
    seed0.mkdir(parents=True)
    # 2,000 frames in 200 s over its last 5,000 (rows 20,000 s apart before them do not count)
    (seed0 / "metrics.csv").write_text("frames,wall_time_s\n1000,100\n106000,20000\n110000,20400\n112000,20600\n")
    (seed0 / "config.yaml").write_text("eval:\n  at_frames: [100000, 200000, 300000]\n")
    runner.main(["status", str(runs)])
    first = capsys.readouterr().out.splitlines()[0]
    # 10 frames/s: 200k is 88,000 frames (2.4 h) away, the step's 1M 888,000 (24.7 h)
    assert "1 partial (at 112,000 frames; 10.0 frames/s over its last 5,000: 200k in 2.4 h, 1M in 24.7 h), 4 pending" in first


def test_page_refuses_a_page_without_its_block(published, tmp_path, capsys):
    page = tmp_path / "p.md"
    page.write_text("# no block\n")
    with pytest.raises(SystemExit) as stop:
        runner.main(["page", "--from", str(published), "--page", str(page), "--figure", str(tmp_path / "f.png")])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "has no generated block" in err


@pytest.mark.parametrize("name", sorted(runner.RUN_NAMES))
def test_the_committed_page_matches_the_committed_files(tmp_path, name):
    """docs/<name>.md's generated block is what `runners.fidelity page --name <name>` makes of docs/data/<name>."""
    if not (ROOT / "docs" / "data" / name).is_dir():
        pytest.skip(f"nothing of {name} published yet")
    committed = ROOT / "docs" / f"{name}.md"
    page = tmp_path / f"{name}.md"
    shutil.copyfile(committed, page)
    runner.main(["page", "--name", name, "--page", str(page), "--figure", str(tmp_path / "img" / f"{name}.png")])
    assert page.read_text() == committed.read_text()


def test_experiment_fidelity_composes_and_passes_the_sweep_check():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "runners.grid", "experiment=fidelity",
                           "hydra.sweep.dir=/nonexistent/fidelity", "--summary"], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "fidelity: 3 jobs (3 packs), 15 runs: 0 done, 0 partial, 15 pending" in proc.stdout
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["experiment=fidelity", "controller=mc", "cell=5hz_substituted",
                                           "seeds=[0,1,2,3,4]"])
    assert cfg.total_frames == 1_000_000 and cfg.freq == 5 and cfg.obs.name == "substituted"
    assert list(cfg.eval.at_frames) == list(range(100_000, 1_000_001, 100_000))


def test_train_runs_two_chains_in_order_and_passes_sigterm_on(tmp_path, monkeypatch):
    """`runners.fidelity train`: chains side by side, a chain's commands one after another, SIGTERM to the
    children, and no later stage after a stop."""
    import signal
    import threading
    import time

    ready, later = tmp_path / "ready", tmp_path / "b2"
    waits = ("import signal, sys, time; signal.signal(signal.SIGTERM, lambda *a: sys.exit(3)); "
             f"open({str(ready)!r}, 'w').close(); time.sleep(60)")
    never = tmp_path / "stage2"
    monkeypatch.setattr(runner, "stages", lambda runs: [{
        "a": [[sys.executable, "-c", waits]],
        "b": [[sys.executable, "-c", "print('b1')"], [sys.executable, "-c", f"open({str(later)!r}, 'w').close()"]]},
        {"c": [[sys.executable, "-c", f"open({str(never)!r}, 'w').close()"]]}])
    lowered = []
    monkeypatch.setattr(runner, "lower_session_priority", lambda: lowered.append(True))  # not this test's group
    previous = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)

    def terminate_when_ready():
        for _ in range(600):
            if ready.exists() and later.exists():
                break
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=terminate_when_ready, daemon=True).start()
    try:
        started = time.monotonic()
        code = runner.run_chains(tmp_path / "runs")
    finally:
        signal.signal(signal.SIGTERM, previous[0])
        signal.signal(signal.SIGINT, previous[1])
    assert code == 3 and time.monotonic() - started < 30       # the waiting child got SIGTERM and stopped
    assert later.exists()                                      # chain b ran its second command after its first
    assert (tmp_path / "runs.b.log").read_text().strip() == "b1"
    assert lowered == [True]                                   # the session's group asked for nice 19 once
    assert not never.exists()                                  # stopped: the next stage did not start


def test_train_starts_a_stage_once_the_one_before_ended_well_and_none_after_a_failure(tmp_path, monkeypatch):
    """Stage 2's command finds stage 1's slow command's file (exit 0, else 5); a failed command (exit 4)
    ends the plan: its stage's other chains finish, no later stage starts."""
    monkeypatch.setattr(runner, "lower_session_priority", lambda: True)
    slow, after = tmp_path / "slow", tmp_path / "after"
    write = "import time; time.sleep(0.5); open({!r}, 'w').close()"
    check = f"import os, sys; sys.exit(0 if os.path.exists({str(slow)!r}) else 5)"
    monkeypatch.setattr(runner, "stages", lambda runs: [
        {"a": [[sys.executable, "-c", write.format(str(slow))]], "b": [[sys.executable, "-c", "pass"]]},
        {"c": [[sys.executable, "-c", check]]}])
    assert runner.run_chains(tmp_path / "runs") == 0
    monkeypatch.setattr(runner, "stages", lambda runs: [
        {"a": [[sys.executable, "-c", "import sys; sys.exit(4)"]], "b": [[sys.executable, "-c", "pass"]]},
        {"c": [[sys.executable, "-c", f"open({str(after)!r}, 'w').close()"]]}])
    assert runner.run_chains(tmp_path / "runs2") == 4 and not after.exists()


def test_replay_reads_a_run_folder_against_its_publication(tiny_run, tmp_path, capsys):
    """`replay --from RUNS --against docs/data/NAME`: a run started again compares each budget it
    recomputed, straight from its run folders, with the published one (2026-12-25)."""
    root, _ = tiny_run
    dest = tmp_path / "published"
    publish(root, dest)
    with pytest.raises(SystemExit) as stop:
        runner.main(["replay", "--from", str(root), "--against", str(dest)])
    assert stop.value.code == 0 and "Every shared budget (2) replays published." in capsys.readouterr().out


def test_status_says_whether_the_recomputed_budgets_are_the_published_ones(tiny_run, tmp_path):
    root, _ = tiny_run
    runs, dest = tmp_path / "fidelity2", tmp_path / "published"
    shutil.copytree(root, runs)
    assert runner.recomputed_status(runs, dest) is None                         # nothing published yet
    publish(runs, dest)
    same = runner.recomputed_status(runs, dest)
    assert same.startswith(f"recomputed budgets against {dest}: the published ones (deterministic rows the same: MC ")
    assert same.count(" 2 of 2") == 2                                           # budgets 100 and 200, 2 episodes each
    episodes = runs / "monoped" / "substituted" / "5hz" / "mc" / "seed0" / "results_at" / "200.episodes.csv"
    rows = episodes.read_text().splitlines()
    head, first = rows[0].split(","), rows[1].split(",")
    first[head.index("return")] = "123.0"                                       # one deterministic episode differs
    episodes.write_text("\n".join([rows[0], ",".join(first), *rows[2:]]) + "\n")
    differs = runner.recomputed_status(runs, dest)
    assert ": NOT all the published ones (" in differs and "differs: seed 0 (1 of 2)" in differs
    (runs / "monoped" / "substituted" / "5hz" / "mc" / "seed0" / "config.yaml").write_text("seed: 0\n")  # unreadable as a run
    assert runner.recomputed_status(runs, dest).startswith(f"recomputed budgets against {dest}: not compared (")
