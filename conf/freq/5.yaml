# Control frequency ν_c = 5 Hz: commands held for 600/5 substeps.
# Any divisor of the simulation rate: freq.hz=<Hz>
hz: 5
