# FI-600: fixed impedance at 600 Nm/rad (SPEC §4)
name: fi
stiffness: 600
tag: fi${.stiffness}
