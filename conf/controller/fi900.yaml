# FI-900: fixed impedance at 900 Nm/rad (docs/experiment.md §4)
name: fi
stiffness: 900
tag: fi${.stiffness}
