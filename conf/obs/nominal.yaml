# o_t = s_t, the full state (docs/experiment.md §5)
name: nominal
