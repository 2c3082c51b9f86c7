# Hydra's basic sweeper, checking every job's config before the first job starts
# (hydra_plugins/muscoord_sweeper): one bad value refuses the whole sweep at once.
_target_: hydra_plugins.muscoord_sweeper.checked_sweeper.CheckedSweeper
max_batch_size: null
params: null
