# o_t = [z, φ_b, joint angles, ẋ, ż]: no angular velocities (docs/experiment.md §5)
name: partial
