# The monoped body and its hopping task (docs/experiment.md §2, §5, §6). Every number of the
# experiment lives here; the code reads it from this file and nowhere else.
name: monoped
mjcf: monoped.xml            # muscoord/bodies/<mjcf>: Hopper-v4 geometry
joints: [hip, knee, ankle]   # actuated joints, in experiment §2's order
# Biarticular pairs, by joint name; each is a servo on a fixed tendon of both joints.
biarticular: [[hip, knee], [knee, ankle]]
observation_conditions: [nominal, delayed, partial, delayed_partial, substituted]
sim_hz: 600                  # simulation rate ν_s (timestep 1/600 s)
density: 4500.0              # kg/m^3 for every body geom: about 71 kg (4.5 x Hopper)
mass_scale: 1.0              # multiplies every mass and inertia (relative to density)
segments:                    # m: Hopper-v4 geometry; lengths along the leg, capsule radii
  torso: {length: 0.4, radius: 0.05}
  thigh: {length: 0.45, radius: 0.05}
  shank: {length: 0.5, radius: 0.04}
  foot: {back: 0.13, front: 0.26, radius: 0.06}   # from x=-back to x=+front at the ankle
init_z: 1.25                 # m: torso-centre height at reset (the foot starts 4 cm above z=0)
friction:                    # sliding friction; MuJoCo takes the larger of a pair
  body: 0.9
  foot: 2.0                  # geoms named foot_geom
  ground: 0.9
init_noise: 0.005            # U(-a, a) on every qpos and qvel at reset (Hopper-v4)
terrain:
  flat: false                # true: a flat plane (the velocity-tracking plots)
  spacing: 0.02              # m between height samples along x
  max_height: 0.03           # m: heights drawn from U(0, max_height)
  x_min: -5.0                # m: start area behind the body
  length: 85.0               # m of course: 20 s at up to ~4 m/s
episode_seconds: 20.0
target_velocity: 1.0         # ẋ_d, m/s
healthy:
  z: [0.9, 2.1]              # m, torso-centre height, open interval
  pitch_deg: [-15.0, 30.0]   # torso pitch φ_b, open interval (-π/12, π/6)
qvel_clip: 10.0              # observed velocities clipped to ± this (Hopper-v4)
muscles:
  k_max: 1500.0              # Nm/rad: top of every variable stiffness
  c_kd: 0.02                 # d = sqrt(c_kd k)
  fixed_k_max: 1800.0        # Nm/rad: FI-k allows 0 < k <= this
theta_eq_deg:                # equilibrium-angle ranges, degrees, per joint
  hip: [-60.0, 120.0]
  knee: [-170.0, 0.0]
  ankle: [-60.0, 60.0]
reward:
  ctrl_weight: 2.0e-6        # r_ctrl = -w mean ||τ||^2
  knee_weight: 0.1           # r_knee = -w fraction of substeps with knee > 0
