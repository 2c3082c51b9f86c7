# SAC with the usual defaults (docs/experiment.md §7).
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
# Training runs use the packed learner (muscoord/learners/packed.py, muscoord/packed_sac.py: fused Adam;
# a solo run is a pack of one). The TorchRL SACLoss learner's options (fast_loss, fused_adam, compile,
# compile_mode, cudagraphs) belong to the bench's reference (muscoord/bench/torchrl_sac.py) and are refused here.
num_threads: null           # torch intra-op threads; null: runners.train divides the cores among parallel
                            # jobs (joblib n_jobs, submitit cpus_per_task); 1 is robust on busy 2-core machines
precision: fp32             # fp32 | bf16 | auto (fp32 unless the bf16 verdict, muscoord.hardware.BF16_VERDICT, is "alike", and then
                            # bf16 on CUDA or a CPU whose bf16 matmul measures >= 2x fp32; today "undecided", so fp32
                            # everywhere, docs/training.md): the packed learner's matmuls under autocast in
                            # bfloat16 (weights, Adam state and losses stay fp32); muscoord/packed_sac.py. A run keeps the
                            # precision it started with (precision.json in its folder)
cuda_graphs: true           # device=cuda: the packed update on static buffers, replayed as one CUDA graph after 3
                            # warm-up updates (same kernels, same numbers; CPU: no effect); false: eager launches
