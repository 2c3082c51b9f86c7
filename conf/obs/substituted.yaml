# o_t = [z, φ_b, previous normalized θ_eq command, ẋ, ż]: joint angles replaced by
# the efference copy (SPEC §5)
name: substituted
