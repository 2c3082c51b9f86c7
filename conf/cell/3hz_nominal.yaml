# @package _global_
# One (frequency, condition) cell of the study: 3 Hz, nominal (for grids whose cells are no full product).
defaults:
  - override /obs: nominal
freq: 3
