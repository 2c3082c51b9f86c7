# MO, variable monoarticular impedance (SPEC §4): θ_eq and k per joint, no biarticular pair.
name: mo
tag: mo
