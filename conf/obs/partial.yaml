# o_t = [z, φ_b, joint angles, ẋ, ż]: no angular velocities (SPEC §5)
name: partial
