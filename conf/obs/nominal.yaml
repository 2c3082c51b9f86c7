# o_t = s_t, the full state (SPEC §5)
name: nominal
