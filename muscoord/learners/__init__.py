"""The learners a run trains with, by `algo.name` (muscoord.train.LEARNERS): `packed` (sac), `sb3` (sb3_sac).

Each is a module with `NAME`, `check(cfg, seeds)` (a ConfigError for a pack it cannot
train) and `train(folders, device, cleanup, stop, on_accept) -> {seed: results}` over the
folders muscoord.rundir claimed; both record their run through muscoord.bookkeeping.
"""
