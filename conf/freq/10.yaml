# Control frequency ν_c = 10 Hz: commands held for 600/10 substeps.
# Any divisor of the simulation rate: freq.hz=<Hz>
hz: 10
