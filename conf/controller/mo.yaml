# MO, variable monoarticular impedance (docs/experiment.md §4): θ_eq and k per joint, no biarticular pair.
name: mo
tag: mo
