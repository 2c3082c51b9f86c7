# SAC with the usual defaults (SPEC §7).
hidden: [256, 256]          # MLP widths of actor and both critics, ReLU
lr: 3.0e-4                  # Adam, actor, critics and α
batch_size: 256
buffer_size: 1000000        # replay capacity, transitions
tau: 0.005                  # soft target update
utd_ratio: 1.0              # gradient steps per environment step
alpha_init: 1.0             # entropy temperature at start; tuned to target entropy -d_a
loss_function: l2
warmup_frames: 1000         # uniform-random actions before the policy acts (and learns)
c_nu: 0.5                   # γ = 1 - c_ν / ν_c (20 Hz 0.975, 10 Hz 0.95, 5 Hz 0.9, 3 Hz 0.8333)
gamma: ${discount:${algo.c_nu},${freq}}   # derived; never typed by hand
