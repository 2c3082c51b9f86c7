# @package _global_
# One (frequency, condition) cell of the study: 3 Hz, substituted (for grids whose cells are no full product).
defaults:
  - override /obs: substituted
freq: 3
