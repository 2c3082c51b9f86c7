<!-- muscoord monoped: the Gymnasium Hopper-v4 geometry in local coordinates (docs/experiment.md §2).
     Torso capsule r=0.05 from z=1.45 to 1.05, thigh r=0.05 to z=0.6, shank r=0.04 to z=0.1,
     foot r=0.06 from x=-0.13 to 0.26 at z=0.1. Joint axes (0,-1,0) as Hopper: hip > 0 flexes
     the thigh forward, knee < 0 flexes, knee > 0 hyperextends. Root hinge axis (0,1,0):
     pitch > 0 leans forward. No limits, armature, damping or friction loss: the only joint
     forces are the muscle servos below. Density, friction and the terrain size are set from
     the task config when the model is compiled (muscoord.bodies.model). -->
<mujoco model="muscoord_monoped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0016666666666666668" integrator="Euler"/>
  <default>
    <joint limited="false" armature="0" damping="0" frictionloss="0" stiffness="0"/>
    <geom type="capsule" condim="3" contype="1" conaffinity="1" margin="0.001"
          solimp=".8 .8 .01" solref=".02 1" friction="0.9 0.005 0.0001" density="4500"
          rgba="0.8 0.6 0.4 1"/>
    <position ctrllimited="false" forcelimited="false" kp="0" kv="0"/>
  </default>
  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.7 0.7 0.7" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.6 0.75 0.9" rgb2="0.2 0.3 0.4" width="32" height="512"/>
    <texture name="checker" type="2d" builtin="checker" rgb1="0.55 0.6 0.5" rgb2="0.45 0.5 0.4" width="64" height="64"/>
    <material name="ground" texture="checker" texrepeat="170 2"/>
    <hfield name="terrain" nrow="2" ncol="4251" size="42.5 0.5 0.03 0.1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 5" dir="0 0 -1"/>
    <geom name="ground" type="hfield" hfield="terrain" pos="37.5 0 0" material="ground"
          friction="0.9 0.005 0.0001"/>
    <body name="torso" pos="0 0 1.25">
      <camera name="track" mode="trackcom" pos="0 -3 0" xyaxes="1 0 0 0 0 1"/>
      <joint name="rootx" type="slide" axis="1 0 0"/>
      <joint name="rootz" type="slide" axis="0 0 1" ref="1.25"/>
      <joint name="rooty" type="hinge" axis="0 1 0"/>
      <geom name="torso_geom" fromto="0 0 0.2 0 0 -0.2" size="0.05"/>
      <body name="thigh" pos="0 0 -0.2">
        <joint name="hip" type="hinge" axis="0 -1 0"/>
        <geom name="thigh_geom" fromto="0 0 0 0 0 -0.45" size="0.05"/>
        <body name="shank" pos="0 0 -0.45">
          <joint name="knee" type="hinge" axis="0 -1 0"/>
          <geom name="shank_geom" fromto="0 0 0 0 0 -0.5" size="0.04"/>
          <body name="foot" pos="0 0 -0.5">
            <joint name="ankle" type="hinge" axis="0 -1 0"/>
            <geom name="foot_geom" fromto="-0.13 0 0 0.26 0 0" size="0.06"
                  friction="2.0 0.005 0.0001"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="hip_knee"><joint joint="hip" coef="1"/><joint joint="knee" coef="1"/></fixed>
    <fixed name="knee_ankle"><joint joint="knee" coef="1"/><joint joint="ankle" coef="1"/></fixed>
  </tendon>
  <!-- One position servo per muscle pair; kp = k and kv = d are written every control period. -->
  <actuator>
    <position name="hip" joint="hip"/>
    <position name="knee" joint="knee"/>
    <position name="ankle" joint="ankle"/>
    <position name="hip_knee" tendon="hip_knee"/>
    <position name="knee_ankle" tendon="knee_ankle"/>
  </actuator>
  <!-- Evaluated by mj_step before it integrates: the state each substep's torque came from. -->
  <sensor>
    <jointpos name="pos_hip" joint="hip"/>
    <jointpos name="pos_knee" joint="knee"/>
    <jointpos name="pos_ankle" joint="ankle"/>
    <jointvel name="vel_hip" joint="hip"/>
    <jointvel name="vel_knee" joint="knee"/>
    <jointvel name="vel_ankle" joint="ankle"/>
    <jointactuatorfrc name="torque_hip" joint="hip"/>
    <jointactuatorfrc name="torque_knee" joint="knee"/>
    <jointactuatorfrc name="torque_ankle" joint="ankle"/>
  </sensor>
</mujoco>
