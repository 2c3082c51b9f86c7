# @package _global_
# One (frequency, condition) cell of the study: 5 Hz, nominal (for grids whose cells are no full product).
defaults:
  - override /obs: nominal
freq: 5
