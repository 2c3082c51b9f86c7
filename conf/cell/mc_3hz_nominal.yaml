# @package _global_
# A cell with its controller (for grids that are no full product): mc, 3 Hz, nominal.
defaults:
  - override /controller: mc
  - override /obs: nominal
freq: 3
