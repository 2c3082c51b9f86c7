"""The benchmark code runs and its rows are consistent (speed itself is measured by
`python -m runners.bench`, never asserted in tests)."""

import mujoco
import numpy as np
import pytest

from muscoord.bench.env import env_benchmark, format_env_table, format_step_table, step_breakdown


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
    from muscoord.bench.env import _bare_loop, _interleaved_round, _standing_action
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
                                        (["env", "--freq", "7"], "--freq applies to `bench step` only"),
                                        (["train", "--num-envs", "0"], "--num-envs applies to `bench step` only"),
                                        (["profile", "--threads", "0"], "--threads must be >= 1, got 0")])
def test_bench_bad_input_is_an_error_not_a_trace(argv, words, capsys):
    from runners.bench import main

    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2 and words in capsys.readouterr().err


def test_sb3_contender_leaves_no_log_folder(tmp_path, monkeypatch):
    """SB3's configure() makes tempdir/SB3-<date> per call; the bench must not litter."""
    pytest.importorskip("stable_baselines3")
    import tempfile

    from muscoord.bench.learners import _algo_config, _sb3_learner

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    model = _sb3_learner(_algo_config(batch_size=32), obs_dim=11, action_dim=8, fill=64)
    model.train(gradient_steps=2, batch_size=32)
    assert list(tmp_path.iterdir()) == []


def test_steal_share():
    from muscoord.bench.env import cpu_ticks, steal_share

    assert steal_share((10, 1000), (60, 2000)) == pytest.approx(0.05)
    assert steal_share(None, (60, 2000)) is None and steal_share((10, 1000), (10, 1000)) is None
    ticks = cpu_ticks()  # Linux: (steal, total) with steal part of the total
    assert ticks is None or 0 <= ticks[0] <= ticks[1]


def test_env_goals_say_met_or_missed_and_flag_a_busy_host():
    from muscoord.bench.env import format_env_goals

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


NATIVE = {"model": "test CPU", "flags": {"avx512f": True, "avx512_bf16": True, "amx_bf16": False}, "native_bf16": True}
EMULATED = {"model": "test CPU", "flags": {"avx512f": False, "avx512_bf16": False, "amx_bf16": False},
            "native_bf16": False}
PEAKS = {"fp32": {1: 50.0, 2: 90.0}, "bf16": {1: 100.0, 2: 180.0}}  # GFLOP/s, made up


def test_packed_bench_rows_tables_and_goal_lines():
    """The packed learner's rows (tiny sizes), its tables, and the goal lines `bench train` ends with."""
    import re

    from muscoord.bench import machine
    from muscoord.bench.learners import packed_loop_benchmark, packed_update_benchmark
    from muscoord.bench.tables import format_packed_loop_table, format_packed_updates_table, format_train_goals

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
        assert 0 < r["env_ms"] < r["wall_ms"] and r["env_core_ms"] == pytest.approx(r["env_ms"] * r["cores"])
        assert (r["hidden"], r["batch_size"]) == ([16, 16], 16)
    table = format_packed_updates_table(updates, PEAKS)
    assert "| packed K=5 bf16 |" in table and "16x16 ReLU, batch 16" in table
    assert "| learner-updates/s, all K learners together |" in table
    limit = PEAKS["fp32"][1] / machine.update_gflop([16, 16], 16)  # 1 thread: peak per core x 1 / GFLOP
    k5 = next(r for r in updates if r["contender"] == "K=5 fp32")
    assert f"| {k5['per_learner']:,.1f} | {limit:,.0f} | {k5['per_learner'] / limit:.2f} |" in table
    loop_table = format_packed_loop_table(loop, PEAKS)
    assert loop_table.count("\n") == 3 + len(loop)
    r = loop[2]  # K=5 fp32: the update at the peak per core, plus the env's core-ms as measured
    frame_limit = machine.update_gflop([16, 16], 16) / PEAKS["fp32"][1] * 1e3 + r["env_core_ms"]
    assert f"| {r['core_ms']:.2f} | {frame_limit:.2f} | {r['core_ms'] / frame_limit:.2f} |" in loop_table
    assert "| - | - |" in format_packed_loop_table(loop)  # no peaks measured: no limits

    result = {"packed_updates": updates, "packed_loop": loop, "cpu": NATIVE, "peaks": PEAKS}
    lines = format_train_goals(result, steal=0.0).splitlines()
    assert len(lines) == 2  # one goal per precision, against the limit; the SB3 ratio is no goal
    for line, precision, goal in zip(lines, ["fp32", "bf16"], ["1.3", "1.5"]):
        assert line.startswith(f"goal: packed 5 learners {precision} on test CPU: core-ms per learner-frame at 5 Hz "
                               f"<= {goal}x its limit (1 torch thread")
        row = next(r for r in loop if (r["K"], r["precision"]) == (5, precision))
        limit = machine.update_gflop([16, 16], 16) / PEAKS[precision][1] * 1e3 + row["env_core_ms"]
        ratio = float(re.fullmatch(r".*: [0-9.]+ vs [0-9.]+, ([0-9.]+)x \((met|missed)\)", line).group(1))
        assert ratio == pytest.approx(row["core_ms"] / limit, abs=0.005)
        assert line.endswith("(met)") == (row["core_ms"] / limit <= float(goal))


def test_packed_loop_benchmark_times_the_training_loop_s_own_functions(monkeypatch):
    """The loop benchmark builds its pack with muscoord.learners.packed.build_pack and steps
    and learns through packed.step and packed.learn, the functions training runs: every
    frame a step (warm-up, first-call, timed), every frame past the warm-up an update."""
    from muscoord.bench.learners import packed_loop_benchmark
    from muscoord.learners import packed

    calls = {"build_pack": 0, "step": 0, "learn": 0, "env": 0}

    def counted(name, fn):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return fn(*args, **kwargs)
        return wrapper

    for name in ("build_pack", "step", "learn"):
        monkeypatch.setattr(packed, name, counted(name, getattr(packed, name)))
    frames, warmup = 3, 2
    rows = packed_loop_benchmark(threads=(1,), sizes=(2,), precisions=("fp32",), frames=frames, repeats=1,
                                 warmup=warmup, hidden=[32, 32], batch_size=32)
    assert calls["build_pack"] == 1
    assert calls["step"] == warmup + 2 + frames  # warm-up, first-call paths, one timed round
    assert calls["learn"] == 2 + frames  # none in the warm-up (uniform random actions)
    (row,) = rows
    assert (row["K"], row["threads"], row["hidden"], row["batch_size"]) == (2, 1, [32, 32], 32)
    assert 0 < row["env_ms"] < row["wall_ms"]
    assert row["cores"] == 1  # one torch thread: its envs step on that one core too


@pytest.mark.parametrize("threads", [1, 2])
def test_a_pack_s_envs_step_on_as_many_threads_as_torch_has(threads):
    """build_pack gives mujoco.batch torch's thread count (at most one per env): a run given
    one core (algo.num_threads=1, a joblib or Slurm share) does not step on the others."""
    import torch

    from muscoord.bench.learners import train_config
    from muscoord.learners import packed

    saved = torch.get_num_threads()
    try:
        torch.set_num_threads(threads)
        env, eval_env, *_ = packed.build_pack(train_config(warmup=10, total_frames=20), [0, 1, 2], "cpu")
    finally:
        torch.set_num_threads(saved)
    assert env.base_env.batch.nthread == threads
    assert eval_env.base_env.batch.nthread == threads


def test_sac_update_flops():
    """≈ 0.57 GFLOP per update at the bench's sizes, and exactly the matmul FLOPs that torch
    counts in a real PackedSAC.update (forward and backward) at other sizes."""
    from torch.utils.flop_counter import FlopCounterMode

    from muscoord.bench import machine
    from muscoord.bench.learners import _algo_config, _packed_learner

    assert machine.SAC_UPDATE_GFLOP == pytest.approx(0.57, rel=0.10)
    assert machine.SAC_UPDATE_GFLOP == machine.sac_update_flops(11, 8, [256, 256], 256) / 1e9
    assert machine.sac_update_flops(batch=512) == 2 * machine.sac_update_flops()
    algo = _algo_config(hidden=[32, 24], batch_size=16)
    sac, replay = _packed_learner(algo, 1, "fp32", obs_dim=5, action_dim=3, fill=32, capacity=32)
    batch = replay.sample(16)
    with FlopCounterMode(display=False) as counter:
        sac.update(batch)
    assert counter.get_total_flops() == machine.sac_update_flops(5, 3, [32, 24], 16)


def test_cpu_info_and_matmul_peak(tmp_path):
    from muscoord.bench import machine

    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: Some CPU 9000\nflags\t\t: fpu avx2 avx512f amx_bf16\n")
    info = machine.cpu_info(str(cpuinfo))
    assert info == {"model": "Some CPU 9000", "flags": {"avx512f": True, "avx512_bf16": False, "amx_bf16": True},
                    "native_bf16": True}
    unknown = machine.cpu_info(str(tmp_path / "none"))  # not Linux: what platform says, flags not known
    assert unknown["model"] and unknown["native_bf16"] is None and set(unknown["flags"].values()) == {None}
    assert "native bf16: yes" in machine.format_cpu_line(info)
    peaks = machine.matmul_peaks(threads=(1,), size=64, seconds=0.04, rounds=1)
    assert set(peaks) == {"fp32", "bf16"} and all(peaks[p][1] > 0 for p in peaks)
    # the peak per core: the best per-thread rate measured (fp32: 1 thread's 50, not 2 threads' 90 / 2)
    assert machine.per_core_peak(PEAKS, "fp32") == 50.0 and machine.per_core_peak(PEAKS, "bf16") == 100.0
    assert machine.updates_limit(PEAKS, "fp32", 2) == pytest.approx(2 * 50.0 / machine.SAC_UPDATE_GFLOP)
    assert machine.frame_limit(PEAKS, "fp32", 2, env_core_ms=1.0) == pytest.approx(
        machine.SAC_UPDATE_GFLOP / 50.0 * 1e3 + 1.0)
    assert machine.updates_limit({"fp32": {1: 50.0}}, "bf16", 1) is None and machine.per_core_peak(None, "fp32") is None


def _goal_rows():
    updates = [{"K": 5, "precision": p, "threads": t, "vs_sb3": v}
               for p, t, v in (("fp32", 1, 1.5), ("fp32", 2, 1.9), ("bf16", 1, 5.2), ("bf16", 2, 2.9))]
    loop = [{"K": 5, "precision": p, "threads": t, "cores": 2, "core_ms": c, "env_core_ms": 1.0}
            for p, t, c in (("fp32", 1, 40.0), ("fp32", 2, 30.0), ("bf16", 1, 30.0), ("bf16", 2, 10.0))]
    return updates, loop


def test_train_goals_say_met_or_missed():
    from muscoord.bench import machine
    from muscoord.bench.tables import format_train_goals

    updates, loop = _goal_rows()
    # limits: GFLOP / (peak per core) x 1000 + env core-ms; per core: fp32 50, bf16 100 GFLOP/s
    fp32 = machine.SAC_UPDATE_GFLOP / 50.0 * 1e3 + 1.0  # 12.5: 30 core-ms is 2.40x
    bf16 = machine.SAC_UPDATE_GFLOP / 100.0 * 1e3 + 1.0  # 6.8: 10 core-ms is 1.48x
    result = {"packed_updates": updates, "packed_loop": loop, "cpu": NATIVE, "peaks": PEAKS}
    assert format_train_goals(result, steal=0.05).splitlines() == [
        f"goal: packed 5 learners fp32 on test CPU: core-ms per learner-frame at 5 Hz <= 1.3x its limit (2 torch "
        f"threads, 2 cores): 30.00 vs {fp32:.2f}, {30 / fp32:.2f}x (missed)",
        f"goal: packed 5 learners bf16 on test CPU: core-ms per learner-frame at 5 Hz <= 1.5x its limit (2 torch "
        f"threads, 2 cores): 10.00 vs {bf16:.2f}, {10 / bf16:.2f}x (met)",
        "the host was busy (5.0% CPU steal): every figure reads slow, the ratios less so",
    ]
    assert 10 / bf16 <= 1.5 < 30 / fp32
    loop[1]["core_ms"] = 1.3 * fp32  # at the goal: met
    assert format_train_goals(result).splitlines()[0].endswith(f"{1.3 * fp32:.2f} vs {fp32:.2f}, 1.30x (met)")
    loaded = format_train_goals(result, steal=0.0, load=6.5, cores=2)
    assert loaded.splitlines()[-1].startswith("other processes shared the CPUs (load average 6.5 on 2 cores")
    assert "shared" not in format_train_goals({"packed_updates": updates, "cpu": NATIVE}, steal=0.0, load=1.5, cores=2)
    no_peaks = format_train_goals({"packed_updates": updates, "packed_loop": loop, "cpu": NATIVE})
    assert "its limit: skipped, no matmul peak measured (missed)" in no_peaks


def test_the_sb3_ratio_is_a_reading_in_the_table_not_a_goal():
    """Issue 28: the goals are against the machine's own limit; the ratio to SB3 (whose share
    of the peak depends on the CPU) stays in the packed learner's table only."""
    from muscoord.bench.tables import format_packed_updates_table, format_train_goals

    updates, loop = _goal_rows()
    goals = format_train_goals({"packed_updates": updates, "packed_loop": loop, "cpu": NATIVE, "peaks": PEAKS})
    assert "SB3" not in goals and all(line.startswith("goal: ") for line in goals.splitlines())
    rows = [{**r, "contender": f"K=5 {r['precision']}", "per_learner": 100.0, "hidden": [256, 256], "batch_size": 256,
             "vs_sb3_low": r["vs_sb3"], "vs_sb3_high": r["vs_sb3"]} for r in updates]
    assert "| 1.90x |" in format_packed_updates_table(rows, PEAKS)  # the reading, in its table


def test_train_goals_skip_bf16_without_native_bf16(monkeypatch):
    """bf16 goals only on a CPU with avx512_bf16 or amx_bf16 (cpu_info's flags, faked here)."""
    from muscoord.bench import machine
    from muscoord.bench.tables import format_train_goals

    updates, loop = _goal_rows()
    emulated = {"fp32": {1: 50.0, 2: 90.0}, "bf16": {1: 5.0, 2: 9.0}}  # GFLOP/s: bf16 at 0.10x fp32
    monkeypatch.setattr(machine, "cpu_info", lambda: EMULATED)
    lines = format_train_goals({"packed_updates": updates, "packed_loop": loop, "peaks": emulated}).splitlines()
    assert lines[0].startswith("goal: packed 5 learners fp32 on test CPU: ") and lines[0].endswith("(missed)")
    assert lines[1:] == ["bf16 goal skipped on test CPU: no native bf16 on this CPU (neither avx512_bf16 nor "
                         "amx_bf16: its bf16 matmuls are emulated, its bf16 matmul measured at 0.10x fp32's)"]
    monkeypatch.setattr(machine, "cpu_info", lambda: {**EMULATED, "flags": dict.fromkeys(EMULATED["flags"]),
                                                     "native_bf16": None})
    assert "native bf16 is not known" in format_train_goals({"packed_updates": updates, "packed_loop": loop})
    # no flag names it, but the bf16 matmul measures 2x fp32's (PEAKS): native, as auto reads it
    assert format_train_goals({"packed_updates": updates, "packed_loop": loop, "peaks": PEAKS}).splitlines()[1] \
        .startswith("goal: packed 5 learners bf16 on test CPU: ")
    monkeypatch.setattr(machine, "cpu_info", lambda: NATIVE)
    assert len(format_train_goals({"packed_updates": updates, "packed_loop": loop, "peaks": emulated}).splitlines()) == 2


def test_bench_train_prints_its_tables_and_ends_with_the_goal_lines(monkeypatch, capsys):
    """`python -m runners.bench train`, its benchmarks shrunk to tiny sizes: the CPU and matmul
    peaks first, then the tables, the goal lines last (then at most the busy-machine notes)."""
    import runners.bench
    from muscoord.bench import learners, machine

    def tiny_train_benchmark(repeats, precisions=learners.PACKED_PRECISIONS):
        tiny = dict(hidden=[16, 16], batch_size=16)
        return {"updates": learners.update_benchmark(threads=(1,), updates=2, repeats=1, fill=64),
                "packed_updates": learners.packed_update_benchmark(threads=(1,), updates=2, repeats=repeats,
                                                                   fill=64, precisions=precisions, **tiny),
                "packed_loop": learners.packed_loop_benchmark(threads=(1,), frames=2, repeats=repeats, warmup=4,
                                                              precisions=precisions, **tiny)}

    monkeypatch.setattr(runners.bench, "train_benchmark", tiny_train_benchmark)
    monkeypatch.setattr(runners.bench, "cpu_info", lambda: NATIVE)
    monkeypatch.setattr(runners.bench, "matmul_peaks",
                        lambda seconds: machine.matmul_peaks(threads=(1,), size=64, seconds=0.04, rounds=1))
    runners.bench.main(["train", "--repeats", "1"])
    out = capsys.readouterr().out
    lines = out.rstrip().splitlines()
    assert lines[1].startswith("cpu: test CPU (") and lines[2].startswith("matmul peak (")
    assert lines[3].startswith("SAC update: 0.576 GFLOP")
    assert "SAC gradient updates/s" in out and "Packed SAC" in out and "Packed training loop" in out
    goals = [line for line in lines if line.startswith("goal: ")]
    assert len(goals) == 2 and all(line.endswith(("(met)", "(missed)")) for line in goals)
    assert all(" on test CPU: core-ms per learner-frame at 5 Hz <= " in line for line in goals)
    first = lines.index(goals[0])  # the goal lines come last
    assert lines[first:first + 2] == goals and all("busy" in x or "shared" in x for x in lines[first + 2:])


def test_bench_train_skips_bf16_cells_without_native_bf16(monkeypatch, capsys):
    """On a CPU whose bf16 matmuls are emulated the bf16 cells are left out (said, with the
    measured peaks), unless --bf16 asks for them."""
    import runners.bench
    from muscoord.bench import machine

    asked = []
    monkeypatch.setattr(runners.bench, "train_benchmark", lambda repeats, precisions: asked.append(precisions) or {
        "updates": [], "packed_updates": [], "packed_loop": []})
    monkeypatch.setattr(runners.bench, "format_train_table", lambda result: "")
    monkeypatch.setattr(runners.bench, "format_train_goals", lambda *a, **k: "")
    no_bf16 = {"model": "test CPU", "flags": {"avx512f": False, "avx512_bf16": False, "amx_bf16": False},
               "native_bf16": False}
    monkeypatch.setattr(runners.bench, "cpu_info", lambda: no_bf16)
    monkeypatch.setattr(runners.bench, "matmul_peaks", lambda seconds: {"fp32": {1: 30.0, 2: 55.0},
                                                                        "bf16": {1: 2.0, 2: 3.5}})
    runners.bench.main(["train", "--repeats", "1"])
    runners.bench.main(["train", "--repeats", "1", "--bf16"])
    assert asked == [("fp32",), ("fp32", "bf16")]
    assert "bf16 cells skipped: no native bf16 on this CPU" in capsys.readouterr().out
    assert machine.NATIVE_BF16_FLAGS == ("avx512_bf16", "amx_bf16")


def test_profile_parts_add_up_and_name_the_matmuls():
    """`bench profile`: every op's self time in one category, the rest the Python between
    them; the loop's parts add up to its total, the update the largest of them."""
    from muscoord.bench.profile import CATEGORIES, STEP_PARTS, format_profile, profile_step, profile_update

    update = profile_update(K=2, updates=3, fill=64, peaks={"fp32": {1: 50.0}}, hidden=[32, 32], batch_size=32)
    assert list(update["parts"]) == list(CATEGORIES)
    assert update["parts"][CATEGORIES[0]] > 0 and update["parts"][CATEGORIES[3]] > 0  # matmuls, Adam
    assert sum(update["parts"].values()) == pytest.approx(update["profiled_ms"], rel=0.05)
    assert update["matmul_limit_ms"] > 0 and update["wall_ms"] > 0
    step = profile_step(K=2, frames=3, warmup=2, hidden=[32, 32], batch_size=32)
    assert list(step["parts"]) == list(STEP_PARTS)
    assert sum(step["parts"].values()) == pytest.approx(step["total_ms"])
    assert step["parts"][STEP_PARTS[1]] > 0 and step["parts"][STEP_PARTS[4]] > 0  # physics, update
    text = format_profile(update, step, "cpu: test")
    assert "matmuls (bmm, baddbmm)" in text and "physics (mujoco.batch rollout, C)" in text


def test_importing_muscoord_sets_gomp_spincount_unless_the_user_did():
    """muscoord/__init__.py sets GOMP_SPINCOUNT before torch loads OpenMP (runners import muscoord
    first); a value in the environment is kept."""
    import os
    import subprocess
    import sys

    code = "import runners.train, os; print(os.environ['GOMP_SPINCOUNT'])"
    env = {k: v for k, v in os.environ.items() if k != "GOMP_SPINCOUNT"}
    cwd = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=cwd, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "20000"
    out = subprocess.run([sys.executable, "-c", code], env={**env, "GOMP_SPINCOUNT": "7"}, cwd=cwd,
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "7"
