# @package _global_
# A cell with its controller (for grids that are no full product): fi300, 3 Hz, nominal.
defaults:
  - override /controller: fi300
  - override /obs: nominal
freq: 3
