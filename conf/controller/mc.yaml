# MC, muscle coordination (docs/experiment.md §4): the policy sets θ_eq and k per joint and k per
# biarticular pair. Action layout [θ_eq per joint, k per joint, k per pair].
name: mc
tag: mc
