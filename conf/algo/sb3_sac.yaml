# stable-baselines3's SAC on the Gymnasium env (muscoord/learners/sb3.py), with the docs/experiment.md §7
# settings: python -m runners.train algo=sb3_sac ... (needs the bench extra: stable-baselines3)
name: sb3_sac               # muscoord.train hands a run with this name to muscoord.learners.sb3
run_suffix: -sb3            # run folder .../<controller>-sb3/seed<s> and run_name: apart from algo=sac's
hidden: [256, 256]          # MLP widths of actor and both critics, ReLU (SB3 net_arch)
lr: 3.0e-4                  # Adam, actor, critics and the entropy coefficient
batch_size: 256
buffer_size: 1000000        # replay capacity, transitions; capped at what the run can store
tau: 0.005                  # soft target update
train_freq: 1               # one environment step ...
gradient_steps: 1           # ... then one gradient step (the paper's setting)
warmup_frames: 1000         # SB3 learning_starts: uniform-random actions before the policy acts and learns
ent_coef: auto              # automatic entropy tuning, from 1.0, to target entropy -d_a
c_nu: 0.5                   # γ = 1 - c_ν / ν_c (20 Hz 0.975, 10 Hz 0.95, 5 Hz 0.9, 3 Hz 0.8333)
gamma: ${discount:${algo.c_nu},${freq}}   # derived; never typed by hand
num_threads: null           # torch intra-op threads; null: runners.train divides the cores among parallel
                            # jobs (joblib n_jobs, submitit cpus_per_task); 1 is robust on busy 2-core machines
