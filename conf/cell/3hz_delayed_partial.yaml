# @package _global_
# One (frequency, condition) cell of the study: 3 Hz, delayed_partial (for grids whose cells are no full product).
defaults:
  - override /obs: delayed_partial
freq: 3
