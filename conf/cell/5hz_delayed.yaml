# @package _global_
# One (frequency, condition) cell of the study: 5 Hz, delayed (for grids whose cells are no full product).
defaults:
  - override /obs: delayed
freq: 5
