# @package _global_
# One (frequency, condition) cell of the study: 3 Hz, delayed (for grids whose cells are no full product).
defaults:
  - override /obs: delayed
freq: 3
