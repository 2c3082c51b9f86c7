# Control frequency ν_c = 20 Hz: commands held for 600/20 substeps.
# Any divisor of the simulation rate: freq.hz=<Hz>
hz: 20
