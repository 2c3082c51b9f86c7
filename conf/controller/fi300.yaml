# FI-300: fixed impedance at 300 Nm/rad (SPEC §4)
name: fi
stiffness: 300
tag: fi${.stiffness}
