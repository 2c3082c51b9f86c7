"""The benchmark code runs and its rows are consistent (speed itself is measured by
`python -m runners.bench`, never asserted in tests)."""

import pytest

from muscoord.benchmarks import env_benchmark, format_env_table, format_step_table, step_breakdown


def test_env_benchmark_rows():
    rows = env_benchmark(freqs=(20,), num_envs=(1, 2), repeats=1, seconds=0.5)
    assert [(r["freq"], r["num_envs"]) for r in rows] == [(20, 1), (20, 2)]
    assert rows[0]["bare_sps"] == rows[1]["bare_sps"]  # one bare loop per round, shared
    for r in rows:
        assert r["env_sps"] > 0 and r["ratio"] == pytest.approx(r["env_sps"] / r["bare_sps"])
        assert r["paired_ratio"] > 0
    assert rows[0]["speedup"] == 1.0
    assert rows[1]["speedup"] == pytest.approx(rows[1]["env_sps"] / rows[0]["env_sps"])
    table = format_env_table(rows)
    assert table.count("\n") == 3 and "| 20 | 2 |" in table
    assert rows[0]["physics_speedup"] == 1.0 and rows[1]["physics_speedup"] > 0
    # the rollouts alone against bare, consistent with their speedup column
    assert rows[1]["physics_ratio"] == pytest.approx(rows[0]["physics_ratio"] * rows[1]["physics_speedup"])


def test_step_breakdown_parts_add_up():
    parts = step_breakdown(freq=20, repeats=1, seconds=0.5)
    assert list(parts)[0] == "substeps (mujoco.batch, C)" and list(parts)[-1] == "total"
    pieces = [v for k, v in parts.items() if k != "total"]
    assert sum(pieces) == pytest.approx(parts["total"])
    assert all(v > 0 for k, v in parts.items() if not k.startswith("rest"))
    assert "| total |" in format_step_table(parts, freq=20)


@pytest.mark.parametrize("argv,words", [(["step", "--freq", "7"], "does not divide"),
                                        (["step", "--num-envs", "0"], "num_envs must be")])
def test_bench_bad_input_is_an_error_not_a_trace(argv, words, capsys):
    from runners.bench import main

    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2 and words in capsys.readouterr().err
