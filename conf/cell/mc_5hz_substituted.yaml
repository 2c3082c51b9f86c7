# @package _global_
# A cell with its controller (for grids that are no full product): mc, 5 Hz, substituted.
defaults:
  - override /controller: mc
  - override /obs: substituted
freq: 5
