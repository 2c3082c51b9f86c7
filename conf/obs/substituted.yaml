# o_t = [z, φ_b, previous normalized θ_eq command, ẋ, ż]: joint angles replaced by
# the efference copy (docs/experiment.md §5)
name: substituted
