<!-- muscoord biped: the Gymnasium Walker2d-v4 geometry without feet or ankles (docs/experiment.md §2).
     Torso capsule r=0.05 from z=1.45 to 1.05; per leg a thigh r=0.05 to z=0.6 and a shank
     r=0.04 to z=0.1 whose rounded tip is the foot. Axes and sign conventions as the monoped.
     Joints in experiment §2's order: left hip, left knee, right hip, right knee. -->
<mujoco model="muscoord_biped">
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
      <body name="thigh_left" pos="0 0 -0.2">
        <joint name="hip_left" type="hinge" axis="0 -1 0"/>
        <geom name="thigh_left_geom" fromto="0 0 0 0 0 -0.45" size="0.05" rgba="0.7 0.3 0.6 1"/>
        <body name="shank_left" pos="0 0 -0.45">
          <joint name="knee_left" type="hinge" axis="0 -1 0"/>
          <geom name="shank_left_geom" fromto="0 0 0 0 0 -0.5" size="0.04" rgba="0.7 0.3 0.6 1"/>
          <site name="tip_left" pos="0 0 -0.5" size="0.01"/>
        </body>
      </body>
      <body name="thigh_right" pos="0 0 -0.2">
        <joint name="hip_right" type="hinge" axis="0 -1 0"/>
        <geom name="thigh_right_geom" fromto="0 0 0 0 0 -0.45" size="0.05"/>
        <body name="shank_right" pos="0 0 -0.45">
          <joint name="knee_right" type="hinge" axis="0 -1 0"/>
          <geom name="shank_right_geom" fromto="0 0 0 0 0 -0.5" size="0.04"/>
          <site name="tip_right" pos="0 0 -0.5" size="0.01"/>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="thigh_left" body2="thigh_right"/>
    <exclude body1="shank_left" body2="shank_right"/>
    <exclude body1="thigh_left" body2="shank_right"/>
    <exclude body1="shank_left" body2="thigh_right"/>
  </contact>
  <tendon>
    <fixed name="hip_knee_left"><joint joint="hip_left" coef="1"/><joint joint="knee_left" coef="1"/></fixed>
    <fixed name="hip_knee_right"><joint joint="hip_right" coef="1"/><joint joint="knee_right" coef="1"/></fixed>
  </tendon>
  <actuator>
    <position name="hip_left" joint="hip_left"/>
    <position name="knee_left" joint="knee_left"/>
    <position name="hip_right" joint="hip_right"/>
    <position name="knee_right" joint="knee_right"/>
    <position name="hip_knee_left" tendon="hip_knee_left"/>
    <position name="hip_knee_right" tendon="hip_knee_right"/>
  </actuator>
  <sensor>
    <jointpos name="pos_hip_left" joint="hip_left"/>
    <jointpos name="pos_knee_left" joint="knee_left"/>
    <jointpos name="pos_hip_right" joint="hip_right"/>
    <jointpos name="pos_knee_right" joint="knee_right"/>
    <jointvel name="vel_hip_left" joint="hip_left"/>
    <jointvel name="vel_knee_left" joint="knee_left"/>
    <jointvel name="vel_hip_right" joint="hip_right"/>
    <jointvel name="vel_knee_right" joint="knee_right"/>
    <jointactuatorfrc name="torque_hip_left" joint="hip_left"/>
    <jointactuatorfrc name="torque_knee_left" joint="knee_left"/>
    <jointactuatorfrc name="torque_hip_right" joint="hip_right"/>
    <jointactuatorfrc name="torque_knee_right" joint="knee_right"/>
    <contact name="ground_left" geom1="shank_left_geom" geom2="ground" data="found"/>
    <contact name="ground_right" geom1="shank_right_geom" geom2="ground" data="found"/>
  </sensor>
</mujoco>
