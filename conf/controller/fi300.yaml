# FI-300: fixed impedance at 300 Nm/rad (docs/experiment.md §4)
name: fi
stiffness: 300
tag: fi${.stiffness}
