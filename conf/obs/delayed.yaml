# o_t = [s_{t-1}, a_{t-1}]: the state one control period old plus the last action (docs/experiment.md §5)
name: delayed
