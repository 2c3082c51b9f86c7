"""torch's threads of a run (muscoord.threads): evaluations on eval.num_threads, training on
algo.num_threads, and a run trained on 2 threads and evaluated on 1 computing what 1 thread does."""

import torch
from omegaconf import OmegaConf

from muscoord import bookkeeping
from muscoord.learners import packed
from muscoord.threads import eval_threads, torch_threads
from test_pack import rows, train, without_clock
from test_training import cfg_of


def test_torch_threads_sets_them_within_and_restores_them_after(one_torch_thread):
    with torch_threads(3):
        assert torch.get_num_threads() == 3
        with torch_threads(None):  # None: left as they are
            assert torch.get_num_threads() == 3
    assert torch.get_num_threads() == 1
    try:
        with torch_threads(2):
            raise KeyError("inside")
    except KeyError:
        pass
    assert torch.get_num_threads() == 1  # restored when the block raised too


def test_eval_threads_are_eval_num_threads_else_algo_num_threads_else_none():
    assert eval_threads(cfg_of("algo.num_threads=2", "eval.num_threads=1")) == 1
    assert eval_threads(cfg_of("algo.num_threads=2")) == 2
    assert eval_threads(cfg_of()) is None
    saved = OmegaConf.create({"eval": {"episodes": 10}, "algo": {"num_threads": 1}})  # a run saved before eval.num_threads
    assert eval_threads(saved) == 1


def test_a_pack_evaluates_on_eval_num_threads_and_trains_on_algo_num_threads(tmp_path, monkeypatch, one_torch_thread):
    """Every evaluation (periodic, the budget at 200, the final one, deterministic and sampled) runs on
    eval.num_threads=1 while the pack trains on algo.num_threads=2; without eval.num_threads on 2."""
    seen = []

    def spy(real):
        return lambda *a, **k: seen.append(torch.get_num_threads()) or real(*a, **k)

    monkeypatch.setattr(packed, "evaluate", spy(packed.evaluate))
    monkeypatch.setattr(bookkeeping, "evaluate", spy(bookkeeping.evaluate))
    train(tmp_path / "one", [0, 1], "algo.num_threads=2", "eval.num_threads=1", "eval.at_frames=[200]")
    assert torch.get_num_threads() == 2  # training's, process-wide
    # per seed: periodic at 150 and 300, then the budget at 200 and the final one at 300, each twice (deterministic, sampled)
    assert len(seen) == 2 * (2 + 2 * 2) and set(seen) == {1}
    seen.clear()
    train(tmp_path / "two", [0, 1], "algo.num_threads=2", "eval.at_frames=[200]")
    assert len(seen) == 12 and set(seen) == {2}


def test_training_on_two_threads_and_evaluating_on_one_computes_what_one_thread_does(tmp_path, one_torch_thread):
    """The same metrics.csv (wall time and fps aside) and the same episodes, seed by seed."""
    train(tmp_path / "one", [0, 1], "algo.num_threads=1")
    train(tmp_path / "two", [0, 1], "algo.num_threads=2", "eval.num_threads=1")
    for seed in (0, 1):
        one, two = tmp_path / "one" / f"seed{seed}", tmp_path / "two" / f"seed{seed}"
        assert without_clock(rows(one)) == without_clock(rows(two))
        assert (one / "episodes.csv").read_text() == (two / "episodes.csv").read_text()
