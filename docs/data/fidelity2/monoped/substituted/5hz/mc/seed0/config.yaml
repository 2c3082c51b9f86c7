task:
  name: monoped
  mjcf: monoped.xml
  joints:
  - hip
  - knee
  - ankle
  biarticular:
  - - hip
    - knee
  - - knee
    - ankle
  observation_conditions:
  - nominal
  - delayed
  - partial
  - delayed_partial
  - substituted
  sim_hz: 600
  density: 4500.0
  mass_scale: 1.0
  segments:
    torso:
      length: 0.4
      radius: 0.05
    thigh:
      length: 0.45
      radius: 0.05
    shank:
      length: 0.5
      radius: 0.04
    foot:
      back: 0.13
      front: 0.26
      radius: 0.06
  init_z: 1.25
  friction:
    body: 0.9
    foot: 2.0
    ground: 0.9
  init_noise: 0.005
  terrain:
    flat: false
    spacing: 0.02
    max_height: 0.03
    x_min: -5.0
    length: 85.0
  episode_seconds: 20.0
  target_velocity: 1.0
  healthy:
    z:
    - 0.9
    - 2.1
    pitch_deg:
    - -15.0
    - 30.0
  qvel_clip: 10.0
  muscles:
    k_max: 1500.0
    c_kd: 0.02
    fixed_k_max: 1800.0
  theta_eq_deg:
    hip:
    - -60.0
    - 120.0
    knee:
    - -170.0
    - 0.0
    ankle:
    - -60.0
    - 60.0
  reward:
    ctrl_weight: 2.0e-06
    knee_weight: 0.1
controller:
  name: mc
  tag: mc
obs:
  name: substituted
algo:
  hidden:
  - 256
  - 256
  lr: 0.0003
  batch_size: 256
  buffer_size: 1000000
  tau: 0.005
  utd_ratio: 1.0
  alpha_init: 1.0
  loss_function: l2
  warmup_frames: 1000
  c_nu: 0.5
  gamma: 0.9
  num_threads: 2
  precision: fp32
  cuda_graphs: true
logger:
  name: none
freq: 5
seed: 0
seeds: null
total_frames: 1000000
device: auto
num_envs: 1
frames_per_batch: 1
metrics_interval: 50
deterministic: false
resume: auto
progress: false
eval:
  interval: 5000
  episodes: 10
  final_episodes: 100
  final_stochastic: true
  seed_offset: 1000000
  at_frames:
  - 100000
  - 200000
  - 300000
  - 400000
  - 500000
  - 600000
  - 700000
  - 800000
  - 900000
  - 1000000
  num_threads: 1
checkpoint:
  interval: 5000
  replay_buffer: true
run_name: monoped-substituted-5hz-mc-s0
run_group: monoped-substituted-5hz-mc
provenance:
  versions:
    torch: 2.13.0+cpu
    torchrl: 0.15.0
    tensordict: 0.15.7
    mujoco: 4.2.0
    numpy: 2.4.6
    muscoord: 0.1.0
  git:
    revision: 1badae005498d06b4f647fbb1112a092b879cc0f
    dirty: false
