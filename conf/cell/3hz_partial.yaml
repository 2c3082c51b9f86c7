# @package _global_
# One (frequency, condition) cell of the study: 3 Hz, partial (for grids whose cells are no full product).
defaults:
  - override /obs: partial
freq: 3
