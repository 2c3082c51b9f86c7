"""The benchmark code runs and its rows are consistent (speed itself is measured by
`python -m runners.bench`, never asserted in tests)."""

import mujoco
import numpy as np
import pytest

from muscoord.benchmarks import env_benchmark, format_env_table, format_step_table, step_breakdown


def test_env_benchmark_rows():
    rows = env_benchmark(freqs=(20,), num_envs=(1, 2), repeats=3, seconds=0.5)
    assert [(r["freq"], r["num_envs"]) for r in rows] == [(20, 1), (20, 2)]
    for r in rows:
        assert r["env_sps"] > 0 and r["bare_sps"] > 0 and r["physics_ratio"] > 0
        assert r["ratio_low"] <= r["ratio"] <= r["ratio_high"]
    assert rows[0]["speedup"] == 1.0 and rows[0]["physics_speedup"] == 1.0
    assert rows[1]["speedup"] > 0 and rows[1]["physics_speedup"] > 0  # whole-episode rounds of their own
    table = format_env_table(rows)
    assert table.count("\n") == 3 and "| 20 | 2 |" in table


def test_interleaved_round_runs_every_contender_from_the_same_start():
    """The bare loop, the env and the physics-only env step the same physics: after a
    round, env 0 of each is where the bare loop is (the standing action: θ_eq = 0 and
    k = 1000 Nm/rad on every pair)."""
    from muscoord.benchmarks import _bare_loop, _interleaved_round, _standing_action
    from muscoord.make import make_env

    env, physics = (make_env("monoped", "mc", "nominal", freq=20, num_envs=2, seed=0) for _ in range(2))
    spent = _interleaved_round(env, _standing_action(env), physics, control_steps=5)
    assert spent.shape == (3,) and (spent > 0).all()
    reference = make_env("monoped", "mc", "nominal", freq=20, num_envs=1, seed=0)
    reference.reset()
    model, data = _bare_loop(reference)
    mujoco.mj_step(model, data, nstep=5 * reference.base_env.n_step)
    for e in (env, physics):  # env 0 of each batch: episode 0 of seed 0, as the bare loop
        np.testing.assert_allclose(e.base_env._qpos[0], data.qpos, rtol=0, atol=1e-9)


def test_step_breakdown_parts_add_up():
    parts = step_breakdown(freq=20, repeats=1, seconds=0.5)
    assert list(parts)[0] == "substeps (mujoco.batch, C)" and list(parts)[-1] == "total"
    pieces = [v for k, v in parts.items() if k != "total"]
    assert sum(pieces) == pytest.approx(parts["total"])
    assert all(v > 0 for k, v in parts.items() if not k.startswith("rest"))
    assert "| total |" in format_step_table(parts, freq=20)


@pytest.mark.parametrize("argv,words", [(["step", "--freq", "7"], "does not divide"),
                                        (["step", "--num-envs", "0"], "num_envs must be"),
                                        (["env", "--repeats", "0"], "--repeats must be >= 1, got 0"),
                                        (["env", "--freq", "7"], "--freq apply to `bench step` only"),
                                        (["train", "--num-envs", "0"], "--num-envs apply to `bench step` only")])
def test_bench_bad_input_is_an_error_not_a_trace(argv, words, capsys):
    from runners.bench import main

    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2 and words in capsys.readouterr().err


def test_sb3_contender_leaves_no_log_folder(tmp_path, monkeypatch):
    """SB3's configure() makes tempdir/SB3-<date> per call; the bench must not litter."""
    pytest.importorskip("stable_baselines3")
    import tempfile

    from muscoord.benchmarks import _algo_config, _sb3_learner

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    model = _sb3_learner(_algo_config(batch_size=32), obs_dim=11, action_dim=8, fill=64)
    model.train(gradient_steps=2, batch_size=32)
    assert list(tmp_path.iterdir()) == []


def test_steal_share():
    from muscoord.benchmarks import cpu_ticks, steal_share

    assert steal_share((10, 1000), (60, 2000)) == pytest.approx(0.05)
    assert steal_share(None, (60, 2000)) is None and steal_share((10, 1000), (10, 1000)) is None
    ticks = cpu_ticks()  # Linux: (steal, total) with steal part of the total
    assert ticks is None or 0 <= ticks[0] <= ticks[1]


def test_env_goals_say_met_or_missed_and_flag_a_busy_host():
    from muscoord.benchmarks import format_env_goals

    def row(freq, n, threads, ratio, speedup):
        return {"freq": freq, "num_envs": n, "threads": threads, "ratio": ratio, "speedup": speedup}

    rows = [row(3, 1, 1, 0.93, 1.0), row(3, 8, 2, 1.9, 1.59), row(20, 1, 1, 0.7, 1.0), row(20, 8, 2, 1.6, 1.8)]
    lines = format_env_goals(rows, steal=0.001).splitlines()
    assert lines == [
        "goal: 3 Hz, 1 env, env / bare >= 0.9: 0.930 (met)",
        "goal: 3 Hz, 8 envs on 2 threads >= 1.6x 1 env: 1.59x (missed)",
        "goal: 20 Hz, 8 envs on 2 threads >= 1.6x 1 env: 1.80x (met)",
    ]
    rows[0]["ratio"] = 0.899
    busy = format_env_goals(rows, steal=0.08)
    assert "0.899 (missed)" in busy and "host was busy (8.0% CPU steal)" in busy
    assert "busy" not in format_env_goals(rows, steal=None)


def test_packed_bench_rows_tables_and_goal_lines():
    """The packed learner's rows (tiny sizes), its tables, and the goal lines `bench train` ends with."""
    import re

    from muscoord.benchmarks import (
        format_packed_loop_table,
        format_packed_updates_table,
        format_train_goals,
        packed_loop_benchmark,
        packed_update_benchmark,
    )

    tiny = dict(hidden=[16, 16], batch_size=16)
    updates = packed_update_benchmark(threads=(1,), updates=2, repeats=2, fill=64, **tiny)
    have_sb3 = updates[0]["contender"] == "sb3"
    names = [r["contender"] for r in updates]
    assert names[-4:] == ["K=1 fp32", "K=1 bf16", "K=5 fp32", "K=5 bf16"]
    for r in updates:
        assert r["per_learner"] > 0
        if have_sb3:
            assert r["vs_sb3_low"] <= r["vs_sb3"] <= r["vs_sb3_high"]
    loop = packed_loop_benchmark(threads=(1,), frames=3, repeats=1, warmup=5, **tiny)
    assert [(r["K"], r["precision"]) for r in loop] == [(1, "fp32"), (1, "bf16"), (5, "fp32"), (5, "bf16")]
    for r in loop:  # core-ms = wall ms x cores used, per learner-frame
        assert r["wall_ms"] > 0 and r["cores"] >= r["threads"] and r["core_ms"] == pytest.approx(r["wall_ms"] * r["cores"])
        assert 0 < r["env_ms"] < r["wall_ms"]
    assert "| packed K=5 bf16 |" in format_packed_updates_table(updates) and "16x16 ReLU, batch 16" in \
        format_packed_updates_table(updates)
    assert format_packed_loop_table(loop).count("\n") == 3 + len(loop)

    lines = format_train_goals({"packed_updates": updates, "packed_loop": loop}, steal=0.0).splitlines()
    assert len(lines) == 4
    for line, precision in zip(lines, ["fp32", "bf16", "fp32", "bf16"]):
        assert re.fullmatch(r"goal: packed 5 learners, .*\(" + precision + r", 1 torch thread.*\): .* \((met|missed)\)", line)
    assert lines[2].startswith("goal: packed 5 learners, core-ms per learner-frame at 5 Hz <= 8 (fp32")
    if have_sb3:
        assert lines[0].startswith("goal: packed 5 learners, updates/s per learner vs SB3 >= 3x (fp32")
        value = float(re.search(r": ([0-9.]+)x \(", lines[1]).group(1))
        bf16 = next(r for r in updates if r["contender"] == "K=5 bf16")
        assert value == pytest.approx(bf16["vs_sb3"], abs=0.005)
        assert lines[1].endswith("(met)") == (bf16["vs_sb3"] >= 3.0)


def test_train_goals_say_met_or_missed():
    from muscoord.benchmarks import format_train_goals

    updates = [{"K": 5, "precision": p, "threads": t, "vs_sb3": v}
               for p, t, v in (("fp32", 1, 1.5), ("fp32", 2, 1.9), ("bf16", 1, 3.2), ("bf16", 2, 2.9))]
    loop = [{"K": 5, "precision": p, "threads": t, "cores": 2, "core_ms": c}
            for p, t, c in (("fp32", 1, 9.0), ("fp32", 2, 8.5), ("bf16", 1, 7.9), ("bf16", 2, 6.0))]
    assert format_train_goals({"packed_updates": updates, "packed_loop": loop}, steal=0.05).splitlines() == [
        "goal: packed 5 learners, updates/s per learner vs SB3 >= 3x (fp32, 2 torch threads): 1.90x (missed)",
        "goal: packed 5 learners, updates/s per learner vs SB3 >= 3x (bf16, 1 torch thread): 3.20x (met)",
        "goal: packed 5 learners, core-ms per learner-frame at 5 Hz <= 8 (fp32, 2 torch threads, 2 cores): 8.50 (missed)",
        "goal: packed 5 learners, core-ms per learner-frame at 5 Hz <= 8 (bf16, 2 torch threads, 2 cores): 6.00 (met)",
        "the host was busy (5.0% CPU steal): every figure reads slow, the ratios less so",
    ]
    loaded = format_train_goals({"packed_updates": updates, "packed_loop": loop}, steal=0.0, load=6.5, cores=2)
    assert loaded.splitlines()[-1].startswith("other processes shared the CPUs (load average 6.5 on 2 cores")
    assert "shared" not in format_train_goals({"packed_updates": updates}, steal=0.0, load=1.5, cores=2)


def test_bench_train_prints_its_tables_and_ends_with_the_goal_lines(monkeypatch, capsys):
    """`python -m runners.bench train`, its benchmarks shrunk to tiny sizes."""
    import runners.bench
    from muscoord import benchmarks

    def tiny_train_benchmark(repeats):
        tiny = dict(hidden=[16, 16], batch_size=16)
        return {"updates": benchmarks.update_benchmark(threads=(1,), updates=2, repeats=1, fill=64),
                "frames": benchmarks.frames_benchmark(frames=4, repeats=1, warmup=4, frames_per_batch=2),
                "packed_updates": benchmarks.packed_update_benchmark(threads=(1,), updates=2, repeats=repeats,
                                                                     fill=64, **tiny),
                "packed_loop": benchmarks.packed_loop_benchmark(threads=(1,), frames=2, repeats=repeats, warmup=4,
                                                                **tiny)}

    monkeypatch.setattr(runners.bench, "train_benchmark", tiny_train_benchmark)
    runners.bench.main(["train", "--repeats", "1"])
    out = capsys.readouterr().out
    assert "SAC gradient updates/s" in out and "Packed SAC" in out and "Packed training loop" in out
    lines = out.rstrip().splitlines()
    goals = [line for line in lines if line.startswith("goal: ")]
    assert len(goals) == 4 and all(line.endswith(("(met)", "(missed)")) for line in goals)
    first = lines.index(goals[0])  # the goal lines come last, then at most the busy-machine notes
    assert lines[first:first + 4] == goals and all("busy" in x or "shared" in x for x in lines[first + 4:])
