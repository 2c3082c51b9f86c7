# The biped body (Walker2d-v4 without feet) and its walking task (docs/experiment.md §2, §5, §6).
name: biped
mjcf: biped.xml
joints: [hip_left, knee_left, hip_right, knee_right]
biarticular: [[hip_left, knee_left], [hip_right, knee_right]]
observation_conditions: [nominal, substituted]
# Left/right mirroring: the joint (and pair) index each one swaps with.
mirror_joints: [2, 3, 0, 1]
sim_hz: 600
density: 4500.0              # kg/m^3 for every body geom: about 78 kg
mass_scale: 1.0              # multiplies every mass and inertia (relative to density)
segments:                    # m: Walker2d-v4 geometry without feet; both legs alike
  torso: {length: 0.4, radius: 0.05}
  thigh: {length: 0.45, radius: 0.05}
  shank: {length: 0.5, radius: 0.04}
init_z: 1.25                 # m: torso-centre height at reset (shank tips 6 cm above z=0)
friction:
  body: 0.9
  foot: 0.9                  # no foot geoms on the biped: unused
  ground: 0.9
init_noise: 0.005
terrain:
  flat: false                # true: a flat plane (the velocity-tracking plots)
  spacing: 0.02
  max_height: 0.03
  x_min: -5.0
  length: 85.0
episode_seconds: 20.0
target_velocity: 1.0
healthy:
  z: [0.9, 2.1]
  pitch_deg: [-15.0, 30.0]
qvel_clip: 10.0
muscles:
  k_max: 1500.0
  c_kd: 0.02
  fixed_k_max: 1800.0
theta_eq_deg:
  hip_left: [-60.0, 120.0]
  knee_left: [-170.0, 0.0]
  hip_right: [-60.0, 120.0]
  knee_right: [-170.0, 0.0]
reward:
  ctrl_weight: 2.0e-6        # per leg: r_ctrl^l, r_ctrl^r
  cross_weight: 0.02         # r_cross = w ν_c when the feet's fore-aft order swaps
  ground_weight: 0.5         # r_grd = -w fraction of substeps with both shanks airborne
# m: δ of r_cross's hysteresis on d = x_left - x_right of the shank tips: the order becomes
# "left ahead" only when d > δ, "right ahead" only when d < -δ, else keeps its last value
cross_margin: 0.05
