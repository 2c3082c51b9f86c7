# FI-200: fixed impedance at 200 Nm/rad (docs/experiment.md §4)
name: fi
stiffness: 200
tag: fi${.stiffness}
