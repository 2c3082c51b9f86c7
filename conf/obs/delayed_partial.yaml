# o_t = [partial s_{t-1}, a_{t-1}] (docs/experiment.md §5)
name: delayed_partial
