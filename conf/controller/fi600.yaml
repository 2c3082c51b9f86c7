# FI-600: fixed impedance at 600 Nm/rad (docs/experiment.md §4)
name: fi
stiffness: 600
tag: fi${.stiffness}
