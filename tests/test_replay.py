"""Does one published run replay another (muscoord.report.replay, `runners.fidelity replay`)?
Published folders written by hand: config.yaml and results_at/<frames>.episodes.csv per seed."""

import csv
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from muscoord.config import ConfigError
from muscoord.report import fidelity, replay
from runners import fidelity as runner

COLUMNS = ("policy", "episode", "return", "normalized_return", "success", "forward_speed", "length", "unstable")


def _run(root: Path, tag: str, seed: int, budgets: dict[int, float], *, under: str = "",
         stochastic_shift: float = 0.0, episodes: int = 4) -> Path:
    """A published run below root[/under] with, per budget, `episodes` deterministic and stochastic
    rows whose returns are `base` + 0.1·episode (the stochastic ones shifted by `stochastic_shift`)."""
    folder = root / under / "monoped" / "substituted" / "5hz" / tag / f"seed{seed}"
    (folder / "results_at").mkdir(parents=True)
    OmegaConf.save(OmegaConf.create({"task": {"name": "monoped"}, "controller": {"tag": tag},
                                     "obs": {"name": "substituted"}, "freq": 5, "seed": seed}), folder / "config.yaml")
    for frames, base in budgets.items():
        with (folder / "results_at" / f"{frames}.episodes.csv").open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(COLUMNS)
            for policy, shift in (("deterministic", 0.0), ("stochastic", stochastic_shift)):
                for e in range(episodes):
                    r = base + 0.1 * e + shift
                    w.writerow((policy, e, 200 * r, r, int(r > 0.5), 0.7, 100, 0))
    return folder


@pytest.fixture
def two_runs(tmp_path):
    """The first run: MC seeds 0-2 at 100k and 200k, MO seed 0 at 100k, an ablation at 200k. The second
    run: the same deterministic rows at 100k (stochastic ones drifted), MC at 300k, which the first lacks."""
    first, second = tmp_path / "first", tmp_path / "second"
    for seed in range(3):
        _run(first, "mc", seed, {100_000: 0.1 * seed, 200_000: 0.3})
        _run(second, "mc", seed, {100_000: 0.1 * seed, 200_000: 0.3, 300_000: 0.4}, stochastic_shift=0.01 * seed)
    _run(first, "mo", 0, {100_000: 0.2})
    _run(second, "mo", 0, {100_000: 0.2})
    _run(first, "mc", 0, {200_000: 0.6}, under="ablations/hopper_mass")
    _run(second, "mc", 0, {200_000: 0.6}, under="ablations/hopper_mass")
    return first, second


def test_identical_deterministic_rows_replay_and_drifted_stochastic_ones_are_only_counted(two_runs):
    found = replay.compare(*two_runs)
    assert [(r.group, r.frames, r.seeds) for r in found] == [
        ("MC", 100_000, 3), ("MC", 200_000, 3), ("MC, ablation hopper_mass", 200_000, 1), ("MO", 100_000, 1)]
    mc100 = found[0]
    assert mc100.rows == {"deterministic": 12, "stochastic": 12}
    assert mc100.same == {"deterministic": 12, "stochastic": 4}     # seeds 1 and 2's sampled rows drifted
    assert all(r.replays for r in found)                            # 300k is the second run's alone: not compared
    text = "\n".join(replay.lines(found, "the first run"))
    assert "| MC | 100k | 3 | 12 of 12 | 4 of 12 | yes |" in text
    assert text.endswith("Every shared budget (4) replays the first run.")


def test_one_changed_digit_or_a_missing_episode_does_not_replay_and_names_the_seed(two_runs):
    first, second = two_runs
    path = second / "monoped" / "substituted" / "5hz" / "mc" / "seed1" / "results_at" / "200000.episodes.csv"
    rows = list(csv.reader(path.open()))
    rows[2][3] = rows[2][3][:-1] + str((int(rows[2][3][-1]) + 1) % 10)     # episode 1's return, last digit
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    path = second / "monoped" / "substituted" / "5hz" / "mc" / "seed2" / "results_at" / "100000.episodes.csv"
    rows = list(csv.reader(path.open()))
    with path.open("w", newline="") as f:
        csv.writer(f).writerows(rows[:4] + rows[5:])                        # deterministic episode 3 missing
    found = {(r.group, r.frames): r for r in replay.compare(first, second)}
    assert not found["MC", 200_000].replays and found["MC", 200_000].differing == ("seed 1 (3 of 4)",)
    assert not found["MC", 100_000].replays and found["MC", 100_000].differing == ("seed 2 (3 of 4)",)
    assert found["MO", 100_000].replays
    text = "\n".join(replay.lines(list(found.values()), "the first run"))
    assert "| MC | 200k | 3 | 11 of 12 | 4 of 12 | no: seed 1 (3 of 4) |" in text
    assert "2 of 4 shared budgets replay the first run." in text


def test_replay_command_exits_0_when_every_budget_replays_and_1_when_one_does_not(two_runs, capsys):
    first, second = two_runs
    with pytest.raises(SystemExit) as stop:
        runner.main(["replay", "--from", str(second), "--against", str(first)])
    assert stop.value.code == 0 and "Every shared budget (4) replays first." in capsys.readouterr().out
    (second / "monoped" / "substituted" / "5hz" / "mo" / "seed0" / "results_at" / "100000.episodes.csv").write_text(
        ",".join(COLUMNS) + "\n")
    with pytest.raises(SystemExit) as stop:
        runner.main(["replay", "--from", str(second), "--against", str(first)])
    assert stop.value.code == 1 and "| MO | 100k | 1 | 0 of 4 | 0 of 4 | no: seed 0 (0 of 4) |" in capsys.readouterr().out


def test_replay_of_a_run_that_repeats_none_or_of_an_empty_folder_is_one_line(two_runs, tmp_path, capsys):
    for argv in (["replay", "--name", "fidelity"],
                 ["replay", "--from", str(two_runs[1]), "--against", str(tmp_path / "nothing")]):
        with pytest.raises(SystemExit) as stop:
            runner.main(argv)
        err = capsys.readouterr().err.strip()
        assert stop.value.code == 2 and len(err.splitlines()) == 1 and err.startswith("error: ")
    with pytest.raises(ConfigError, match="no published run"):
        replay.compare(tmp_path / "nothing", two_runs[1])


def test_the_page_of_a_run_that_repeats_another_carries_the_replay_table(two_runs, tmp_path):
    first, second = two_runs
    page = tmp_path / "second.md"
    page.write_text(f"{fidelity.BEGIN}\n{fidelity.END}\n")
    runner.main(["page", "--from", str(second), "--against", str(first), "--page", str(page),
                 "--figure", str(tmp_path / "f.png")])
    text = page.read_text()
    assert "### Replay of first\n" in text and "| MC | 200k | 3 | 12 of 12 |" in text
    assert text.index("### Every seed") < text.index("### Replay of first") < text.index("### Ablations")
    runner.main(["page", "--from", str(second), "--page", str(page), "--figure", str(tmp_path / "f.png")])
    assert "### Replay" not in page.read_text()                      # no --against, no run it repeats: none
