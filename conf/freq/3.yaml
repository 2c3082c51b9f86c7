# Control frequency ν_c = 3 Hz: commands held for 600/3 substeps.
# Any divisor of the simulation rate: freq.hz=<Hz>
hz: 3
